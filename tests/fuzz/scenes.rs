//! Hostile scenes: random mutations of the default scene, made with
//! toml_edit where the result is still TOML (wrong types, out-of-range and
//! non-finite numbers, huge lattices and counts, deleted and unknown keys)
//! and on the text where it is not (duplicate keys, invalid UTF-8, deep
//! nesting, truncation). Shared by `tests/slow/fuzz.rs` and `benches/fuzz.rs`.
#![allow(dead_code)]

use toml_edit::{value, Array, DocumentMut, InlineTable, Item, Table, Value};

use super::mutate::SplitMix64;

/// One hostile scene: its bytes (not necessarily UTF-8) and how it was made.
#[derive(Clone, Debug)]
pub struct SceneMutant {
    pub kind: &'static str,
    pub description: String,
    pub bytes: Vec<u8>,
}

/// Where a table sits: keys, with an index after an array of tables.
#[derive(Clone, Debug)]
enum Step {
    Key(String),
    Index(usize),
}

fn path_name(path: &[Step], key: &str) -> String {
    let mut s = String::new();
    for p in path {
        match p {
            Step::Key(k) => {
                if !s.is_empty() {
                    s.push('.');
                }
                s.push_str(k);
            }
            Step::Index(i) => s.push_str(&format!("[{i}]")),
        }
    }
    if !s.is_empty() {
        s.push('.');
    }
    s + key
}

fn table_at<'a>(root: &'a mut Table, path: &[Step]) -> Option<&'a mut Table> {
    let mut t = root;
    let mut i = 0;
    while i < path.len() {
        let Step::Key(k) = &path[i] else { return None };
        t = match t.get_mut(k)? {
            Item::Table(tt) => tt,
            Item::ArrayOfTables(a) => {
                i += 1;
                let Some(Step::Index(n)) = path.get(i) else { return None };
                a.get_mut(*n)?
            }
            _ => return None,
        };
        i += 1;
    }
    Some(t)
}

/// Every table (by path) and the keys in it that hold values.
fn leaves(t: &Table, path: &mut Vec<Step>, out: &mut Vec<(Vec<Step>, String)>, tables: &mut Vec<Vec<Step>>) {
    tables.push(path.clone());
    for (k, item) in t.iter() {
        match item {
            Item::Value(_) => out.push((path.clone(), k.to_string())),
            Item::Table(tt) => {
                path.push(Step::Key(k.to_string()));
                leaves(tt, path, out, tables);
                path.pop();
            }
            Item::ArrayOfTables(a) => {
                for (n, tt) in a.iter().enumerate() {
                    path.push(Step::Key(k.to_string()));
                    path.push(Step::Index(n));
                    leaves(tt, path, out, tables);
                    path.pop();
                    path.pop();
                }
            }
            Item::None => {}
        }
    }
}

/// Numbers that break naive range checks and arithmetic.
fn special_numbers() -> Vec<(Value, &'static str)> {
    vec![
        (Value::from(f64::NAN), "nan"),
        (Value::from(f64::INFINITY), "inf"),
        (Value::from(f64::NEG_INFINITY), "-inf"),
        (Value::from(0i64), "0"),
        (Value::from(-0.0f64), "-0.0"),
        (Value::from(1e308f64), "1e308"),
        (Value::from(1e-308f64), "1e-308"),
        (Value::from(5e-324f64), "5e-324"),
        (Value::from(-1i64), "-1"),
        (Value::from(-1.0f64), "-1.0"),
        (Value::from(i64::MAX), "i64::MAX"),
        (Value::from(i64::MIN), "i64::MIN"),
        (Value::from(4_294_967_297i64), "2^32+1"),
        (Value::from(1e19f64), "1e19"),
    ]
}

fn wrong_types() -> Vec<(Value, &'static str)> {
    let mut arr = Array::new();
    arr.push(1);
    arr.push("two");
    let mut inline = InlineTable::new();
    inline.insert("a", Value::from(1));
    vec![
        (Value::from("x"), "string \"x\""),
        (Value::from(""), "empty string"),
        (Value::from(true), "true"),
        (Value::from(7i64), "integer 7"),
        (Value::from(0.5f64), "float 0.5"),
        (Value::Array(arr), "mixed array [1, \"two\"]"),
        (Value::Array(Array::new()), "empty array"),
        (Value::InlineTable(inline), "inline table {a = 1}"),
        ("1979-05-27T07:32:00Z".parse::<Value>().unwrap(), "datetime"),
    ]
}

/// Keys whose size drives memory or time, and hostile settings for them.
fn huge_settings() -> Vec<(&'static str, &'static str, &'static str)> {
    vec![
        ("lattice", "size", "[100000, 100000, 100000]"),
        ("lattice", "size", "[4294967296, 1, 1]"),
        ("lattice", "size", "[18446744073709551615, 2, 2]"),
        ("lattice", "size", "[0, 16, 8]"),
        ("lattice", "size", "[1, 1, 1]"),
        ("lattice", "size", "[16, 16]"),
        ("lattice", "size", "[16, 16, 8, 4]"),
        ("lattice", "voxel_size", "0.0"),
        ("lattice", "voxel_size", "1e-300"),
        ("simulation", "steps", "1099511627776"),
        ("simulation", "write_every", "1"),
        ("sources", "bubbles", "1000000000"),
        ("sources", "radius", "1e300"),
        ("lighting", "bands", "1000"),
        ("lighting", "bands", "0"),
        ("lighting", "directions", "1000000000"),
        ("lighting", "directions", "0"),
        ("camera", "image", "[100000, 100000]"),
        ("camera", "image", "[0, 0]"),
        ("camera", "image", "[1, 1]"),
        ("render", "padding", "1000"),
        ("sun", "direction", "[0.0, 0.0, 0.0]"),
        ("camera", "direction", "[0.0, 0.0, 0.0]"),
        ("camera", "up", "[0.0, 1.0, 0.0]"),
    ]
}

/// Draws `count` scene mutants from `default_scene` (the text of `cumulus scene`).
pub fn scene_mutants(default_scene: &str, count: usize, rng: &mut SplitMix64) -> Vec<SceneMutant> {
    let base: DocumentMut = default_scene.parse().expect("the default scene parses");
    let mut keys = Vec::new();
    let mut tables = Vec::new();
    leaves(base.as_table(), &mut Vec::new(), &mut keys, &mut tables);
    let mut out = Vec::new();
    // Kinds in turn, so a small count still covers each one.
    const KINDS: [&str; 13] = [
        "wrong-type",
        "special-number",
        "array-element",
        "huge",
        "delete-key",
        "delete-table",
        "unknown-key",
        "duplicate-key",
        "invalid-utf8",
        "deep-nesting",
        "truncate",
        "two-mutations",
        "table-as-value",
    ];
    for n in 0..count {
        let kind = KINDS[n % KINDS.len()];
        if let Some(m) = one_mutant(kind, &base, default_scene, &keys, &tables, rng) {
            out.push(m);
        }
    }
    out
}

fn one_mutant(
    kind: &'static str,
    base: &DocumentMut,
    text: &str,
    keys: &[(Vec<Step>, String)],
    tables: &[Vec<Step>],
    rng: &mut SplitMix64,
) -> Option<SceneMutant> {
    let mut doc = base.clone();
    let edited = |doc: &DocumentMut, description: String| SceneMutant {
        kind,
        description,
        bytes: doc.to_string().into_bytes(),
    };
    match kind {
        "wrong-type" | "special-number" | "two-mutations" => {
            let rounds = if kind == "two-mutations" { 2 } else { 1 };
            let mut said = Vec::new();
            for _ in 0..rounds {
                let (path, key) = rng.pick(keys).clone();
                let values =
                    if kind == "wrong-type" || rng.below(2) == 0 { wrong_types() } else { special_numbers() };
                let (v, label) = rng.pick(&values).clone();
                table_at(doc.as_table_mut(), &path)?.insert(&key, Item::Value(v));
                said.push(format!("{} = {label}", path_name(&path, &key)));
            }
            Some(edited(&doc, said.join(", ")))
        }
        "array-element" => {
            let arrays: Vec<_> = keys
                .iter()
                .filter(|(p, k)| {
                    let mut d = base.clone();
                    matches!(
                        table_at(d.as_table_mut(), p).and_then(|t| t.get(k)),
                        Some(Item::Value(Value::Array(_)))
                    )
                })
                .collect();
            let (path, key) = (*rng.pick(&arrays)).clone();
            let t = table_at(doc.as_table_mut(), &path)?;
            let arr = t.get_mut(&key)?.as_array_mut()?;
            let i = rng.below(arr.len().max(1));
            let (v, label) = if rng.below(2) == 0 {
                rng.pick(&special_numbers()).clone()
            } else {
                rng.pick(&wrong_types()).clone()
            };
            if i < arr.len() {
                arr.replace(i, v);
            } else {
                arr.push(v);
            }
            Some(edited(&doc, format!("{}[{i}] = {label}", path_name(&path, &key))))
        }
        "huge" => {
            let (table, key, literal) = *rng.pick(&huge_settings());
            let v: Value = literal.parse().ok()?;
            doc.get_mut(table)?.as_table_mut()?.insert(key, value(v));
            Some(edited(&doc, format!("{table}.{key} = {literal}")))
        }
        "delete-key" => {
            let (path, key) = rng.pick(keys).clone();
            table_at(doc.as_table_mut(), &path)?.remove(&key);
            Some(edited(&doc, format!("deleted {}", path_name(&path, &key))))
        }
        "delete-table" => {
            let top: Vec<String> =
                base.as_table().iter().filter(|(_, i)| !i.is_value()).map(|(k, _)| k.to_string()).collect();
            let k = rng.pick(&top).clone();
            doc.remove(&k);
            Some(edited(&doc, format!("deleted table [{k}]")))
        }
        "table-as-value" => {
            let top: Vec<String> =
                base.as_table().iter().filter(|(_, i)| !i.is_value()).map(|(k, _)| k.to_string()).collect();
            let k = rng.pick(&top).clone();
            doc.insert(&k, value(5));
            Some(edited(&doc, format!("table [{k}] replaced by {k} = 5")))
        }
        "unknown-key" => {
            let path = rng.pick(tables).clone();
            let t = table_at(doc.as_table_mut(), &path)?;
            if rng.below(3) == 0 {
                let mut sub = Table::new();
                sub.insert("x", value(1));
                t.insert("bogus_table", Item::Table(sub));
                Some(edited(&doc, format!("unknown table {}", path_name(&path, "bogus_table"))))
            } else {
                t.insert("bogus_key", value(1));
                Some(edited(&doc, format!("unknown key {}", path_name(&path, "bogus_key"))))
            }
        }
        "duplicate-key" => {
            // toml_edit refuses duplicates, so copy an assignment line in the text.
            let lines: Vec<&str> = text.lines().collect();
            let assignments: Vec<usize> = lines
                .iter()
                .enumerate()
                .filter(|(_, l)| {
                    let l = l.trim_start();
                    !l.starts_with('#') && !l.starts_with('[') && l.contains(" = ")
                })
                .map(|(i, _)| i)
                .collect();
            let i = *rng.pick(&assignments);
            let mut v: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
            let copy = if rng.below(2) == 0 {
                v[i].clone()
            } else {
                format!("{} = 1", v[i].split(" = ").next()?.trim())
            };
            v.insert(i + 1, copy.clone());
            Some(SceneMutant {
                kind,
                description: format!("line {} duplicated as {copy:?}", i + 1),
                bytes: (v.join("\n") + "\n").into_bytes(),
            })
        }
        "invalid-utf8" => {
            let seqs: [(&[u8], &str); 4] = [
                (b"\xff\xfe", "ff fe"),
                (b"\xc3", "lone c3"),
                (b"\xed\xa0\x80", "surrogate ed a0 80"),
                (b"\x80", "stray 80"),
            ];
            let (seq, label) = *rng.pick(&seqs);
            let mut b = text.as_bytes().to_vec();
            // At a character boundary, so only the inserted bytes are invalid.
            let mut at = rng.below(b.len());
            while !text.is_char_boundary(at) {
                at -= 1;
            }
            b.splice(at..at, seq.iter().copied());
            Some(SceneMutant { kind, description: format!("bytes {label} inserted at {at}"), bytes: b })
        }
        "deep-nesting" => {
            let forms = ["array", "header", "inline-table"];
            let form = *rng.pick(&forms);
            let mut b = text.as_bytes().to_vec();
            match form {
                "array" => b.extend(format!("deep = {}\n", "[".repeat(100_000)).into_bytes()),
                "header" => b.extend(format!("{}\n", "[".repeat(100_000)).into_bytes()),
                _ => b.extend(
                    format!("deep = {}1{}\n", "{a = ".repeat(20_000), "}".repeat(20_000)).into_bytes(),
                ),
            }
            Some(SceneMutant {
                kind,
                description: format!("deep nesting appended ({form}, 100000 levels)"),
                bytes: b,
            })
        }
        "truncate" => {
            let at = rng.below(text.len());
            Some(SceneMutant {
                kind,
                description: format!("truncated to {at} of {} bytes", text.len()),
                bytes: text.as_bytes()[..at].to_vec(),
            })
        }
        _ => unreachable!("unknown scene mutation {kind}"),
    }
}

/// The accepted scene made cheap to run: a 16×16×8 lattice, a few steps and
/// a small image, so each run takes about a second. None when toml_edit
/// cannot parse it (cumulus accepted something that is not TOML: reported
/// by the caller).
pub fn shrink_for_run(scene: &[u8], steps: i64) -> Option<String> {
    let mut doc: DocumentMut = std::str::from_utf8(scene).ok()?.parse().ok()?;
    let mut size = Array::new();
    for n in [16, 16, 8] {
        size.push(n as i64);
    }
    if let Some(t) = doc.get_mut("lattice").and_then(Item::as_table_mut) {
        t.insert("size", value(size));
    }
    if let Some(t) = doc.get_mut("simulation").and_then(Item::as_table_mut) {
        t.insert("steps", value(steps));
    }
    Some(doc.to_string())
}

/// Scene mutants that broke the contract in a bench campaign (seed 12),
/// replayed as fixed cases: each is planned and, if accepted, always run.
pub fn fixed_scene_mutants(default_scene: &str) -> Vec<SceneMutant> {
    let edit = |what: &str, f: &dyn Fn(&mut DocumentMut)| {
        let mut doc: DocumentMut = default_scene.parse().expect("the default scene parses");
        f(&mut doc);
        SceneMutant { kind: "fixed", description: what.to_string(), bytes: doc.to_string().into_bytes() }
    };
    let set = |table: &'static str, key: &'static str, literal: &'static str| {
        move |doc: &mut DocumentMut| {
            doc[table][key] = value(literal.parse::<Value>().unwrap());
        }
    };
    vec![
        // The simulation clamps with NaN bounds: a panic in f32::clamp.
        edit("lattice.voxel_size = 1e-300", &set("lattice", "voxel_size", "1e-300")),
        // Every source allocated up front: an abort, 32 GB.
        edit("sources.bubbles = 1000000000", &set("sources", "bubbles", "1000000000")),
        // Without [lighting] the light stage's chunk size is 0: a panic.
        edit("deleted table [lighting]", &|d| {
            d.remove("lighting");
        }),
        // The .vdb write fails after the preview was written: a leftover PNG.
        edit(
            "lattice.origin = [-3175.0, i64::MIN, 25.0]",
            &set("lattice", "origin", "[-3175.0, -9223372036854775808, 25.0]"),
        ),
        // The glTF output fails after the preview was written: a leftover PNG.
        edit("deleted table [simulation]", &|d| {
            d.remove("simulation");
        }),
    ]
}
