//! Engine-ready light: a lit cloud packed into 8 channels, two RGBA
//! attributes of an Unreal Sparse Volume Texture or any renderer's
//! emission and density grids (docs/engines.md, which derives the formula
//! and states its error).
//!
//! The SH light of a lit file is `bands²` grids per light component, which
//! only cumulus's readers turn into radiance. Packed, one voxel holds:
//!
//! - `extinction` σt' (per unit length; the medium the light was solved
//!   for: σt scaled by δ-M's 1 − α·f, [`crate::light::delta_m`]);
//! - `scatter_color` S (RGB): the scattered light's band 0, the sun's
//!   colour and the sky's already applied, the beam left out;
//! - `scatter_direction` w: the scattered light's band 1 as the relative
//!   change of its luminance along a view direction, |w| ≤ 1;
//! - `sun_transmittance` T: e^{−τ'} to the sun.
//!
//! The light a voxel scatters towards an eye looking along d, per unit σs'
//! = α'·σt', is then
//! `J(d) ≈ S·(1 + w·d) + sun_color·T·p_HG(g, sun·d)/(1 − f)`, with α', g,
//! f, the sun's direction and colour in the file metadata. The SH bands
//! above 1 and band 1's colour are what the packing leaves out.

use anyhow::{ensure, Result};
use glam::Vec3;

use crate::grid::frame::Frame;
use crate::grid::{GridData, Meta, Metadata, NamedGrid, ScalarGrid, VectorGrid};
use crate::light::delta_m::Truncation;
use crate::light::lit_grid::{self, key, LitGrids, Scattered, ViewWeights};

pub const EXTINCTION: &str = "extinction";
pub const SCATTER_COLOR: &str = "scatter_color";
pub const SCATTER_DIRECTION: &str = "scatter_direction";
/// The metadata key of the scattering albedo α' to use with `extinction`.
pub const SCATTER_ALBEDO: &str = "scatter_albedo";
/// The metadata key holding the formula, for whoever opens the file.
pub const FORMULA_KEY: &str = "packed_light";
pub const FORMULA: &str = "J(d) = scatter_color*(1 + dot(scatter_direction, d)) + \
    sun_color*sun_transmittance*HG(phase_g, dot(sun_direction, d))/(1 - delta_m_fraction); \
    d: the view direction; emission per unit length = scatter_albedo*extinction*J(d)";

/// Rec. 709 luminance weights: the packing keeps band 1 of the luminance.
const LUMINANCE: [f32; 3] = [0.2126, 0.7152, 0.0722];

/// The packed grids (in cumulus's frame) and the file metadata that goes
/// with them.
pub struct Packed {
    pub grids: Vec<NamedGrid>,
    pub metadata: Metadata,
}

/// Directions the packing error is measured over: a Fibonacci sphere.
pub const ERROR_DIRECTIONS: usize = 64;

/// Packs the light `lit` of a cloud of σt `sigma_t` (as
/// [`LitGrids::read`] gives it). Voxels without light (σt at most the
/// light's threshold) get zeros, except their extinction. Also returns the
/// packing's error ([`packing_error`]).
pub fn pack(sigma_t: &ScalarGrid, lit: LitGrids, file_meta: &Metadata) -> Result<(Packed, f64)> {
    let (bands, truncation) = (lit.bands, lit.truncation);
    let scattered = lit.scattered();
    let packed = pack_scattered(sigma_t, &scattered, bands, truncation, file_meta)?;
    let error = packing_error(&scattered, bands, &truncation, &packed);
    Ok((packed, error))
}

fn pack_scattered(
    sigma_t: &ScalarGrid,
    scattered: &Scattered,
    bands: usize,
    truncation: Truncation,
    file_meta: &Metadata,
) -> Result<Packed> {
    let Scattered { lights, sun } = scattered;
    // The weights of coefficient k in J(d) are linear in d for band 1, so
    // J's band 1 along d is Σ_a d_a·(its weights at the axis e_a).
    let band0 = lit_grid::coefficient_weights(bands, &truncation, Vec3::Z)[0];
    let axes = [Vec3::X, Vec3::Y, Vec3::Z].map(|e| lit_grid::coefficient_weights(bands, &truncation, e));
    let (dims, h, o) = (sigma_t.dims(), sigma_t.voxel_size(), sigma_t.origin());
    let mut color: VectorGrid = VectorGrid::new(dims, h, o)?;
    let mut direction: VectorGrid = VectorGrid::new(dims, h, o)?;
    for light in lights {
        ensure!(light.coefficients.iter().all(|c| c.dims() == dims), "light grids do not cover the density");
    }
    for n in 0..sigma_t.len() {
        let mut s = [0.0f32; 3];
        let mut a = [[0.0f32; 3]; 3]; // [channel][axis]
        for light in lights {
            let c: Vec<f32> = light.coefficients.iter().map(|g| g.data()[n]).collect();
            for ch in 0..3 {
                s[ch] += light.color[ch] * c[0] * band0;
                if bands > 1 {
                    for (axis, w) in axes.iter().enumerate() {
                        let linear: f32 = (1..4).map(|k| c[k] * w[k]).sum();
                        a[ch][axis] += light.color[ch] * linear;
                    }
                }
            }
        }
        let lum = |v: [f32; 3]| (0..3).map(|ch| LUMINANCE[ch] * v[ch]).sum::<f32>();
        let s_lum = lum(s);
        let mut w = [0.0f32; 3];
        if s_lum > 0.0 {
            w = [0, 1, 2].map(|axis| lum([a[0][axis], a[1][axis], a[2][axis]]) / s_lum);
            // Past |w| = 1, 1 + w·d would go below zero backwards.
            let len = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
            if len > 1.0 {
                w = w.map(|c| c / len);
            }
        }
        color.data_mut()[n] = s.map(|v| v.max(0.0));
        direction.data_mut()[n] = w;
    }
    let mut extinction = sigma_t.clone();
    truncation.scale_extinction(extinction.data_mut());
    let mut grids = vec![
        NamedGrid::fog(EXTINCTION, extinction),
        NamedGrid::vector(SCATTER_COLOR, color),
        NamedGrid::vector(SCATTER_DIRECTION, direction),
    ];
    let mut metadata: Metadata = [key::SUN_COLOR, key::PHASE_G, key::DELTA_M_FRACTION, key::SUN_DIRECTION]
        .into_iter()
        .filter_map(|k| Some((k.to_string(), file_meta.get(k)?.clone())))
        .collect();
    if let Some(sun) = sun {
        grids.push(NamedGrid::fog(lit_grid::SUN_TRANSMITTANCE, sun.transmittance.clone()));
        metadata.insert(key::SUN_DIRECTION.into(), Meta::Vec3(sun.direction.to_array().map(f64::from)));
        metadata.insert(key::SUN_COLOR.into(), Meta::Vec3(sun.color.map(f64::from)));
    }
    metadata.insert(key::PHASE_G.into(), Meta::Float(truncation.g as f64));
    metadata.insert(key::DELTA_M_FRACTION.into(), Meta::Float(truncation.fraction as f64));
    metadata.insert(SCATTER_ALBEDO.into(), Meta::Float(truncation.albedo() as f64));
    metadata.insert(FORMULA_KEY.into(), Meta::String(FORMULA.into()));
    Ok(Packed { grids, metadata })
}

/// The packed J(d) against the SH light's, where there is light: the
/// relative RMS difference over every lit voxel, [`ERROR_DIRECTIONS`]
/// directions and the three colour channels, √(Σ|J_packed − J|²/Σ|J|²).
/// J is the renderers' ([`lit_grid::ViewWeights`]: every band, the beam
/// with the exact lobe).
pub fn packing_error(scattered: &Scattered, bands: usize, truncation: &Truncation, packed: &Packed) -> f64 {
    let (Some(GridData::Vector(color)), Some(GridData::Vector(direction))) =
        (packed.grid(SCATTER_COLOR), packed.grid(SCATTER_DIRECTION))
    else {
        return f64::NAN;
    };
    let sun = scattered.sun.as_ref();
    let (mut diff, mut total) = (0.0f64, 0.0f64);
    for d in fibonacci_sphere(ERROR_DIRECTIONS) {
        let weights = ViewWeights::new(bands, truncation, sun.map(|s| s.direction), d);
        let beam = sun.map_or(0.0, |s| truncation.beam_weight(s.direction, d));
        for n in 0..color.len() {
            let (s, w) = (color.data()[n], direction.data()[n]);
            if s == [0.0; 3] {
                continue; // no light here
            }
            let t = sun.map_or(0.0, |s| s.transmittance.data()[n]);
            let lobe = 1.0 + w[0] * d.x + w[1] * d.y + w[2] * d.z;
            let mut full = [0.0f32; 3];
            for light in &scattered.lights {
                let c: Vec<f32> = light.coefficients.iter().map(|g| g.data()[n]).collect();
                let j = weights.radiance(&c, 0.0);
                (0..3).for_each(|ch| full[ch] += light.color[ch] * j);
            }
            for ch in 0..3 {
                let beam = sun.map_or(0.0, |s| s.color[ch] * t * beam);
                let (exact, approx) = (full[ch] + beam, s[ch] * lobe + beam);
                diff += ((approx - exact) as f64).powi(2);
                total += (exact as f64).powi(2);
            }
        }
    }
    if total > 0.0 {
        (diff / total).sqrt()
    } else {
        0.0
    }
}

/// `n` nearly uniform unit vectors (a Fibonacci lattice).
pub fn fibonacci_sphere(n: usize) -> Vec<Vec3> {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - (2.0 * i as f32 + 1.0) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let phi = golden * i as f32;
            Vec3::new(r * phi.cos(), r * phi.sin(), z)
        })
        .collect()
}

impl Packed {
    /// The packed cloud in the axes and units of `frame`: grids turned and
    /// scaled ([`Frame::from_cumulus`]), the sun's direction turned with
    /// them, the frame recorded.
    pub fn in_frame(self, frame: &Frame) -> Result<Packed> {
        let Packed { grids, mut metadata } = self;
        let grids = frame.all_from_cumulus(grids, EXTINCTION)?;
        if let Some(Meta::Vec3(d)) = metadata.get(key::SUN_DIRECTION) {
            let turned = frame.direction_from_cumulus(*d);
            metadata.insert(key::SUN_DIRECTION.into(), Meta::Vec3(turned));
        }
        frame.record(&mut metadata);
        Ok(Packed { grids, metadata })
    }

    /// The packed grid named `name` as a dense scalar or vector grid.
    pub fn grid(&self, name: &str) -> Option<&GridData> {
        self.grids.iter().find(|g| g.name == name).map(|g| &g.data)
    }
}
