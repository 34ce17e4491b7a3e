//! Saved spectra (`.cuspec`): a preview session that starts without
//! recomputing them.
//!
//! Layout: the 16-byte magic `CUMULUS-SPECTRA\0`, a little-endian u32
//! version, a u64 header length, the header (JSON: one entry per cloud,
//! everything a frame needs but the data), then each cloud's spectra as
//! little-endian (re, im) pairs in [`Spectra`]'s order: f32, or bfloat16
//! when the header says `precision: "half"`. Lengths are
//! checked against the header before anything is allocated.

use std::io::{BufReader, BufWriter, Read, Write};
use std::path::Path;

use anyhow::{bail, ensure, Context, Result};
use glam::Vec3;
use rustfft::num_complex::Complex32;
use serde::{Deserialize, Serialize};

use super::fourier::{Depth, Prepared};
use super::spectrum::{HalfComplex, Spectra, Values};
use crate::grid::check_allocation;
use crate::light::delta_m::Truncation;
use crate::output::write_atomically;
use crate::scene::{Interpolation, Precision};

const MAGIC: &[u8; 16] = b"CUMULUS-SPECTRA\0";
const VERSION: u32 = 1;

#[derive(Serialize, Deserialize)]
struct Header {
    name: String,
    dims: [usize; 3],
    n: [usize; 3],
    count: usize,
    voxel_size: f32,
    padding: usize,
    premultiplied: Option<Interpolation>,
    centre: [f32; 3],
    radius: f32,
    bounds: [[f32; 3]; 2],
    bands: usize,
    /// The cloud's own g, and (files written before δ-M have neither) its
    /// albedo and δ-M fraction.
    g: f32,
    #[serde(default = "one")]
    albedo: f32,
    #[serde(default)]
    delta_m_fraction: f32,
    colors: Vec<[f32; 3]>,
    sun: Option<([f32; 3], [f32; 3])>,
    depth: Depth,
    interpolation: Interpolation,
    /// The clouds' mean chord, weighted by volume (files written before
    /// per-cloud chords: the lattice's one chord).
    chord: f32,
    /// How many connected clouds ψ gave a chord of their own, and the
    /// shortest and longest (absent in older files: one cloud of `chord`).
    /// ψ is baked into the spectra, so nothing per voxel is stored.
    #[serde(default)]
    clouds: Option<usize>,
    #[serde(default)]
    chord_range: Option<[f32; 2]>,
    /// The in-scattered radiance bound per channel (files written before
    /// it existed have none: their frames are not clamped).
    #[serde(default)]
    radiance_bound: Option<[f32; 3]>,
    /// How the values are stored (files written before half precision: f32).
    #[serde(default = "full")]
    precision: Precision,
}

fn full() -> Precision {
    Precision::Full
}

fn one() -> f32 {
    1.0
}

/// Writes the prepared clouds to `path` (atomically).
pub fn save(path: &Path, clouds: &[Prepared]) -> Result<()> {
    let headers: Vec<Header> = clouds
        .iter()
        .map(|c| Header {
            name: c.name.clone(),
            dims: c.spectra.dims,
            n: c.spectra.n,
            count: c.spectra.count,
            voxel_size: c.spectra.voxel_size,
            padding: c.spectra.padding,
            premultiplied: c.spectra.premultiplied,
            centre: c.centre.to_array(),
            radius: c.radius,
            bounds: [c.bounds.0.to_array(), c.bounds.1.to_array()],
            bands: c.bands,
            g: c.truncation.g,
            albedo: c.truncation.albedo,
            delta_m_fraction: c.truncation.fraction,
            colors: c.colors.clone(),
            sun: c.sun.map(|(d, c)| (d.to_array(), c)),
            depth: c.depth,
            interpolation: c.interpolation,
            chord: c.chord,
            clouds: Some(c.clouds),
            chord_range: Some([c.chord_range.0, c.chord_range.1]),
            radiance_bound: c.radiance_bound.iter().all(|b| b.is_finite()).then_some(c.radiance_bound),
            precision: c.spectra.data.precision(),
        })
        .collect();
    let header = serde_json::to_vec(&headers)?;
    write_atomically(path, |tmp| {
        let mut w = BufWriter::new(std::fs::File::create(tmp)?);
        w.write_all(MAGIC)?;
        w.write_all(&VERSION.to_le_bytes())?;
        w.write_all(&(header.len() as u64).to_le_bytes())?;
        w.write_all(&header)?;
        for c in clouds {
            match &c.spectra.data {
                Values::Full(values) => {
                    for v in values {
                        w.write_all(&v.re.to_le_bytes())?;
                        w.write_all(&v.im.to_le_bytes())?;
                    }
                }
                Values::Half(values) => {
                    for v in values {
                        w.write_all(&v.0.to_le_bytes())?;
                    }
                }
            }
        }
        w.flush()?;
        Ok(())
    })
    .with_context(|| format!("writing spectra {}", path.display()))
}

/// Reads clouds saved by [`save`].
pub fn load(path: &Path) -> Result<Vec<Prepared>> {
    let file = || format!("{}", path.display());
    let f = std::fs::File::open(path).with_context(|| format!("opening spectra {}", file()))?;
    let size = f.metadata()?.len();
    let mut r = BufReader::new(f);
    let mut magic = [0u8; 16];
    r.read_exact(&mut magic).ok();
    ensure!(&magic == MAGIC, "{}: not a cumulus spectra file (bad magic number)", file());
    let mut word = [0u8; 4];
    r.read_exact(&mut word).with_context(|| format!("{}: truncated header", file()))?;
    let version = u32::from_le_bytes(word);
    ensure!(version == VERSION, "{}: spectra format version {version}, this cumulus reads {VERSION}", file());
    let mut len = [0u8; 8];
    r.read_exact(&mut len).with_context(|| format!("{}: truncated header", file()))?;
    let len = u64::from_le_bytes(len);
    ensure!(len <= size.saturating_sub(28), "{}: header length {len} exceeds the file", file());
    let mut header = vec![0u8; len as usize];
    r.read_exact(&mut header).with_context(|| format!("{}: truncated header", file()))?;
    let headers: Vec<Header> =
        serde_json::from_slice(&header).with_context(|| format!("{}: damaged header", file()))?;
    let values = |h: &Header| -> Option<u64> {
        let half = h.n[0] as u64 / 2 + 1;
        half.checked_mul(h.n[1] as u64)?.checked_mul(h.n[2] as u64)?.checked_mul(h.count as u64)
    };
    let mut expected = 28 + len;
    for h in &headers {
        let v = values(h).with_context(|| format!("{}: cloud '{}': sizes overflow", file(), h.name))?;
        ensure!(
            h.dims.iter().zip(&h.n).all(|(d, n)| *d >= 1 && n >= d)
                && (1..=crate::light::sh::MAX_BANDS).contains(&h.bands)
                && h.count == 1 + h.colors.len() * h.bands * h.bands + usize::from(h.sun.is_some())
                && h.voxel_size.is_finite()
                && h.voxel_size > 0.0,
            "{}: cloud '{}': inconsistent sizes in the header",
            file(),
            h.name
        );
        ensure!(
            h.g.abs() < 1.0
                && (0.0..=1.0).contains(&h.albedo)
                && (0.0..=h.g.abs()).contains(&h.delta_m_fraction),
            "{}: cloud '{}': g {}, albedo {} or delta_m_fraction {} out of range",
            file(),
            h.name,
            h.g,
            h.albedo,
            h.delta_m_fraction
        );
        expected = expected.saturating_add(v.saturating_mul(h.precision.bytes() as u64));
    }
    ensure!(size == expected, "{}: {size} bytes, but its header describes {expected}", file());
    let mut out = Vec::new();
    for h in headers {
        let v = values(&h).expect("checked above") as usize;
        let bytes_per_value = h.precision.bytes();
        check_allocation((v * bytes_per_value) as u128, &format!("the spectra of cloud '{}'", h.name))?;
        let mut bytes = vec![0u8; v * bytes_per_value];
        r.read_exact(&mut bytes)
            .with_context(|| format!("{}: cloud '{}': truncated data", file(), h.name))?;
        let word = |i: usize| u32::from_le_bytes(bytes[i..i + 4].try_into().expect("4 bytes"));
        let data = match h.precision {
            Precision::Full => Values::Full(
                (0..v)
                    .map(|i| Complex32::new(f32::from_bits(word(8 * i)), f32::from_bits(word(8 * i + 4))))
                    .collect(),
            ),
            Precision::Half => Values::Half((0..v).map(|i| HalfComplex(word(4 * i))).collect()),
        };
        drop(bytes);
        if let Some(i) = (0..v).position(|i| {
            let c = data.get(i);
            !c.re.is_finite() || !c.im.is_finite()
        }) {
            bail!("{}: cloud '{}': value {i} is not finite", file(), h.name);
        }
        let spectra = Spectra {
            dims: h.dims,
            n: h.n,
            count: h.count,
            voxel_size: h.voxel_size,
            padding: h.padding,
            premultiplied: h.premultiplied,
            data,
        };
        out.push(Prepared {
            name: h.name,
            spectra,
            centre: Vec3::from_array(h.centre),
            radius: h.radius,
            bounds: (Vec3::from_array(h.bounds[0]), Vec3::from_array(h.bounds[1])),
            bands: h.bands,
            truncation: Truncation { albedo: h.albedo, g: h.g, fraction: h.delta_m_fraction },
            colors: h.colors,
            sun: h.sun.map(|(d, c)| (Vec3::from_array(d), c)),
            depth: h.depth,
            interpolation: h.interpolation,
            chord: h.chord,
            clouds: h.clouds.unwrap_or(1),
            chord_range: h.chord_range.map_or((h.chord, h.chord), |[a, b]| (a, b)),
            radiance_bound: h.radiance_bound.unwrap_or([f32::INFINITY; 3]),
        });
    }
    Ok(out)
}
