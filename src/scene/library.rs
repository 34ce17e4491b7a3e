//! `[library]`: one scene, many varied clouds – an asset pack or a training
//! set. Variant `i` is the scene with `lattice.seed = library.seed + i` and
//! each key of `[library.vary]` set for it: `[min, max]` draws a value
//! uniformly (integers when both ends are) from the variant's own random
//! stream, `{ values = [...] }` takes `values[i % len]`. Every output file
//! of variant `i` carries the suffix `_v0007` (four digits or more).
//!
//! A variant depends only on the scene and its index, never on which
//! machine or in which order it runs (the farm's contract).

use std::collections::BTreeMap;

use anyhow::{anyhow, bail, Result};
use serde::{Deserialize, Serialize};

use super::Scene;
use crate::rng::SplitMix64;

/// Variants a library may hold.
pub const MAX_VARIANTS: usize = 100_000;
/// Keys `[library.vary]` may set.
pub const MAX_VARIED: usize = 64;
/// Values one `{ values = [...] }` may list.
pub const MAX_VALUES: usize = 10_000;

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Library {
    pub count: usize,
    /// Variant i's lattice seed is `seed + i`; its draws come from stream i of this seed.
    #[serde(default)]
    pub seed: u64,
    /// Dotted scene keys (`sources.heat`) → `[min, max]` or `{ values = [...] }`.
    #[serde(default)]
    pub vary: BTreeMap<String, toml::Value>,
}

/// The file-name suffix of variant `i`.
pub fn suffix(i: usize) -> String {
    format!("v{i:04}")
}

/// FNV-1a of a key: each varied key draws from its own stream.
fn key_stream(key: &str) -> u64 {
    key.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

impl Library {
    /// The value `key` takes in variant `i`; `integer` when the scene's
    /// value there is one.
    fn value(&self, key: &str, spec: &toml::Value, i: usize, integer: bool) -> Result<toml::Value> {
        let at = || format!("library.vary.\"{key}\"");
        match spec {
            toml::Value::Array(range) => {
                let [lo, hi] = range.as_slice() else {
                    bail!("{}: a range is [min, max], got {} values", at(), range.len());
                };
                let mut rng = SplitMix64::for_stream(self.seed ^ key_stream(key), i as u64);
                if integer {
                    let (Some(a), Some(b)) = (lo.as_integer(), hi.as_integer()) else {
                        bail!("{}: the scene's value is an integer: give integer ends", at());
                    };
                    if a > b {
                        bail!("{}: min {a} is above max {b}", at());
                    }
                    let span = (b as i128 - a as i128 + 1) as u128;
                    return Ok(toml::Value::Integer(
                        (a as i128 + (rng.next_u64() as u128 % span) as i128) as i64,
                    ));
                }
                let num = |v: &toml::Value| match v {
                    toml::Value::Integer(n) => Some(*n as f64),
                    toml::Value::Float(x) if x.is_finite() => Some(*x),
                    _ => None,
                };
                let (Some(a), Some(b)) = (num(lo), num(hi)) else {
                    bail!("{}: a range's ends must be finite numbers", at());
                };
                if a > b {
                    bail!("{}: min {a} is above max {b}", at());
                }
                let u = (rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
                Ok(toml::Value::Float(a + u * (b - a)))
            }
            toml::Value::Table(t) => {
                let values = match (t.len(), t.get("values")) {
                    (1, Some(toml::Value::Array(v))) => v,
                    _ => bail!("{}: a list is {{ values = [...] }}", at()),
                };
                if values.is_empty() || values.len() > MAX_VALUES {
                    bail!("{}: values must list 1 to {MAX_VALUES} entries, got {}", at(), values.len());
                }
                Ok(values[i % values.len()].clone())
            }
            _ => bail!("{}: must be [min, max] or {{ values = [...] }}", at()),
        }
    }

    /// The bounds serde cannot state, checked when the scene loads.
    pub fn check(&self) -> std::result::Result<(), (String, String)> {
        if !(1..=MAX_VARIANTS).contains(&self.count) {
            return Err(("library.count".into(), format!("must be 1 to {MAX_VARIANTS}, got {}", self.count)));
        }
        if self.vary.len() > MAX_VARIED {
            return Err((
                "library.vary".into(),
                format!("sets at most {MAX_VARIED} keys, got {}", self.vary.len()),
            ));
        }
        for key in self.vary.keys() {
            if key.starts_with("library") || key.starts_with("output") || key.starts_with("clouds") {
                return Err((
                    format!("library.vary.\"{key}\""),
                    "the library, outputs and clouds do not vary".into(),
                ));
            }
        }
        Ok(())
    }
}

fn library_of(scene: &Scene) -> Result<&Library> {
    scene.library.as_ref().ok_or_else(|| anyhow!("scene '{}' has no [library]", scene.name))
}

/// The values variant `i` of `scene` sets, by key.
pub fn parameters(scene: &Scene, i: usize) -> Result<BTreeMap<String, toml::Value>> {
    let lib = library_of(scene)?;
    let root = toml::Value::try_from(scene).map_err(|e| anyhow!("{e}"))?;
    lib.vary
        .iter()
        .map(|(key, spec)| {
            let integer =
                lookup(&root, key).map_err(|e| anyhow!("library.vary.\"{key}\": {e}"))?.is_integer();
            Ok((key.clone(), lib.value(key, spec, i, integer)?))
        })
        .collect()
}

/// Variant `i` of a scene with `[library]`: validated like a scene of its
/// own, its outputs suffixed, without `[library]`.
pub fn variant(scene: &Scene, i: usize) -> Result<Scene> {
    let lib = library_of(scene)?;
    if i >= lib.count {
        bail!("variant {i} is out of range: the library has {} (0..={})", lib.count, lib.count - 1);
    }
    let mut value = toml::Value::try_from(scene).map_err(|e| anyhow!("{e}"))?;
    for (key, v) in parameters(scene, i)? {
        set(&mut value, &key, v).map_err(|e| anyhow!("library.vary.\"{key}\": {e}"))?;
    }
    let mut v: Scene = value.try_into().map_err(|e| anyhow!("variant {i}: {e}"))?;
    v.library = None;
    v.base_dir = scene.base_dir.clone();
    v.lattice.seed = lib.seed.wrapping_add(i as u64);
    v.validate().map_err(|(key, msg)| anyhow!("variant {i}: {key}: {msg}"))?;
    let tag = suffix(i);
    let s = |p: &mut std::path::PathBuf| *p = crate::scene::suffixed(p, &tag);
    v.output.vdb.iter_mut().for_each(|o| s(&mut o.path));
    v.output.preview.iter_mut().for_each(|o| s(&mut o.path));
    v.output.report.iter_mut().for_each(|o| s(&mut o.path));
    v.output.gltf.iter_mut().for_each(|o| s(&mut o.path));
    v.name = format!("{}_{tag}", scene.name);
    Ok(v)
}

/// The value at dotted `key`; a key the scene does not have is an error
/// (a typo, not a new key).
fn lookup<'a>(root: &'a toml::Value, key: &str) -> Result<&'a toml::Value> {
    key.split('.').try_fold(root, |node, part| {
        node.as_table()
            .and_then(|t| t.get(part))
            .ok_or_else(|| anyhow!("the scene has no key '{key}' to vary"))
    })
}

/// Sets dotted `key` of `root` to `v`; the key must be one the scene has
/// (a typo is an error, not a new key) and keep its kind of value.
fn set(root: &mut toml::Value, key: &str, v: toml::Value) -> Result<()> {
    let mut node = root;
    let parts: Vec<&str> = key.split('.').collect();
    for (n, part) in parts.iter().enumerate() {
        let table =
            node.as_table_mut().ok_or_else(|| anyhow!("'{}' is not a table", parts[..n].join(".")))?;
        let entry = table.get_mut(*part).ok_or_else(|| anyhow!("the scene has no key '{key}' to vary"))?;
        if n + 1 == parts.len() {
            let same_kind = match (&*entry, &v) {
                (toml::Value::Float(_), toml::Value::Integer(_) | toml::Value::Float(_)) => true,
                (a, b) => std::mem::discriminant(a) == std::mem::discriminant(b),
            };
            if !same_kind {
                bail!("'{key}' is a {}, not a {}", entry.type_str(), v.type_str());
            }
            *entry = match (&*entry, v) {
                (toml::Value::Float(_), toml::Value::Integer(n)) => toml::Value::Float(n as f64),
                (_, v) => v,
            };
            return Ok(());
        }
        node = entry;
    }
    unreachable!("a key has at least one part")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn library(extra: &str) -> Scene {
        let text = format!(
            "{}\n[library]\ncount = 8\nseed = 100\n[library.vary]\n\"sources.heat\" = [0.3, 0.5]\n\"sources.bubbles\" = [4, 9]\n\"atmosphere.inversion_height\" = {{ values = [1200.0, 1800.0] }}\n{extra}",
            crate::scene::DEFAULT_SCENE
        );
        Scene::from_toml(&text, ".".into()).unwrap()
    }

    #[test]
    fn variants_draw_within_their_ranges_and_depend_only_on_their_index() {
        let s = library("");
        for i in 0..8 {
            let v = variant(&s, i).unwrap();
            assert!((0.3..=0.5).contains(&v.sources.heat), "{}", v.sources.heat);
            assert!((4..=9).contains(&v.sources.bubbles));
            assert_eq!(v.atmosphere.inversion_height, [1200.0, 1800.0][i % 2]);
            assert_eq!(v.lattice.seed, 100 + i as u64);
            assert_eq!(
                v.output.vdb[0].path,
                std::path::PathBuf::from(format!("cumulus_default_v{i:04}.vdb"))
            );
            // The same index gives the same variant, whatever ran before.
            assert_eq!(variant(&s, i).unwrap().sources.heat, v.sources.heat);
        }
        let heats: std::collections::BTreeSet<u64> =
            (0..8).map(|i| variant(&s, i).unwrap().sources.heat.to_bits()).collect();
        assert!(heats.len() > 4, "the draws vary");
    }

    #[test]
    fn bad_libraries_name_the_key() {
        let s = library("");
        assert!(variant(&s, 8).unwrap_err().to_string().contains("out of range"));
        let mut bad = s.clone();
        bad.library
            .as_mut()
            .unwrap()
            .vary
            .insert("sources.heet".into(), toml::Value::Array(vec![1.into(), 2.into()]));
        assert!(variant(&bad, 0).unwrap_err().to_string().contains("no key 'sources.heet'"));
        let mut bad = s.clone();
        bad.library
            .as_mut()
            .unwrap()
            .vary
            .insert("name".into(), toml::Value::Array(vec![1.into(), 2.into()]));
        assert!(variant(&bad, 0).unwrap_err().to_string().contains("is a string"));
        let mut bad = s;
        bad.library
            .as_mut()
            .unwrap()
            .vary
            .insert("sources.heat".into(), toml::Value::Array(vec![5.0.into(), 1.0.into()]));
        assert!(variant(&bad, 0).unwrap_err().to_string().contains("above max"));
    }
}
