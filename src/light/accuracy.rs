//! `cumulus light-accuracy`: the fast and the converged mode against the
//! Monte Carlo reference on three small clouds (thin, medium, optically
//! thick), with the time each took — one point each on the
//! accuracy-versus-time curve.
//!
//! The clouds are spheres with a smooth edge in an n³ grid, lit by the sun
//! alone (no sky, no ground), so every difference is the lighting method's.
//! Compared per cloud voxel (every `stride`-th voxel along each axis, σt
//! above 1% of the peak):
//! - `fluence`: ∫ L_in dω without the sun's beam, √(4π)·c₀₀ of the diffuse
//!   coefficients (exact at any band count);
//! - `in_scattered`: J(x, d) = ∫ p(ω·d) L_in dω for three views — facing the
//!   sun's side (d = −sun), across (d ⊥ sun) and into the sun (d = sun) —
//!   what the renderer turns into radiance, SH truncation included.
//!
//! Errors are relative RMS over the voxels, `sqrt(Σ(a − r)² / Σ r²)`, beside
//! the reference's own noise (the same ratio for its standard errors).

use std::time::Instant;

use anyhow::Result;
use glam::Vec3;
use serde::Serialize;

use super::model::{Component, Medium};
use super::monte_carlo::{self, ReferenceSettings};
use super::{light, Effects, Settings};
use crate::grid::ScalarGrid;
use crate::scene::LightMode;

#[derive(Clone, Debug)]
pub struct AccuracySettings {
    /// Grid size per axis.
    pub size: usize,
    /// Compare every `stride`-th voxel along each axis.
    pub stride: usize,
    /// Monte Carlo paths per voxel and estimate.
    pub paths: usize,
    pub bands: usize,
    pub directions: usize,
    pub albedo: f32,
    pub g: f32,
    pub sun: Vec3,
    pub seed: u64,
    /// δ-M truncation in both modes (the reference traces the cloud itself).
    pub delta_m: bool,
}

impl Default for AccuracySettings {
    fn default() -> Self {
        AccuracySettings {
            size: 16,
            stride: 2,
            paths: 4096,
            bands: 3,
            directions: 64,
            albedo: 0.9,
            g: 0.6,
            sun: Vec3::new(0.4, -0.3, 0.87).normalize(),
            seed: 1,
            delta_m: true,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct MethodError {
    pub mode: LightMode,
    pub seconds: f64,
    pub iterations: usize,
    pub fluence: f64,
    /// One per view: −sun, across, +sun.
    pub in_scattered: [f64; 3],
}

#[derive(Clone, Debug, Serialize)]
pub struct CloudAccuracy {
    pub cloud: &'static str,
    /// Optical depth through the cloud's centre.
    pub optical_diameter: f64,
    pub voxels: usize,
    pub reference_seconds: f64,
    /// The reference's relative noise: fluence, then the three views.
    pub reference_noise: [f64; 4],
    pub methods: Vec<MethodError>,
}

/// A sphere of radius 0.4·n with a smooth edge whose centre line has optical
/// depth `tau` across the grid (voxel size 1).
pub fn sphere(n: usize, tau: f32) -> ScalarGrid {
    let c = (n as f32 - 1.0) / 2.0;
    let r = 0.4 * n as f32;
    let shape = |d: f32| (1.0 - (d / r).powi(2)).max(0.0);
    let data: Vec<f32> = (0..n * n * n)
        .map(|i| {
            let p = Vec3::new((i % n) as f32, ((i / n) % n) as f32, (i / (n * n)) as f32);
            shape((p - Vec3::splat(c)).length())
        })
        .collect();
    // ∫ (1 − x²/r²) dx over [−r, r] = 4r/3.
    let scale = tau / (4.0 * r / 3.0);
    let data = data.into_iter().map(|v| v * scale).collect();
    ScalarGrid::from_vec([n; 3], 1.0, [0.0; 3], data).expect("sizes match")
}

fn relative_rms(a: &[f64], r: &[f64]) -> f64 {
    let num: f64 = a.iter().zip(r).map(|(a, r)| (a - r) * (a - r)).sum();
    let den: f64 = r.iter().map(|r| r * r).sum();
    if den > 0.0 {
        (num / den).sqrt()
    } else {
        0.0
    }
}

pub fn run(s: &AccuracySettings) -> Result<Vec<CloudAccuracy>> {
    let across = s.sun.any_orthonormal_vector();
    let views = [-s.sun, across, s.sun];
    let mut out = Vec::new();
    for (name, tau) in [("thin", 0.5f32), ("medium", 4.0), ("thick", 20.0)] {
        let density = sphere(s.size, tau);
        let peak = density.data().iter().cloned().fold(0.0, f32::max);
        let n = s.size;
        let cells: Vec<[usize; 3]> = (0..n * n * n)
            .filter(|&i| {
                let (x, y, z) = (i % n, (i / n) % n, i / (n * n));
                x % s.stride == 0 && y % s.stride == 0 && z % s.stride == 0 && density.data()[i] > 0.01 * peak
            })
            .map(|i| [i % n, (i / n) % n, i / (n * n)])
            .collect();
        let settings = Settings {
            effects: Effects { sky: false, ground: false, ..Effects::all() },
            bands: s.bands,
            albedo: s.albedo,
            g: s.g,
            mode: LightMode::Fast,
            directions: s.directions,
            tolerance: 1e-4,
            max_iterations: 500,
            // The report measures each mode's error against the reference,
            // converged or not.
            allow_unconverged: true,
            delta_m: s.delta_m,
            threshold: 0.0,
            sun: s.sun,
            sun_color: [1.0; 3],
            sky_zenith: [0.0; 3],
            sky_horizon: [0.0; 3],
            ground_albedo: 0.0,
            bake: Default::default(),
        };
        let medium = Medium {
            sigma_t: density.data(),
            dims: density.dims(),
            voxel_size: 1.0,
            albedo: s.albedo,
            g: s.g,
        };
        let t = Instant::now();
        let refs = monte_carlo::trace(
            &medium,
            &settings.environment(),
            Component::Sun,
            &cells,
            &views,
            &ReferenceSettings { paths: s.paths, seed: s.seed, max_events: 100_000 },
        );
        let reference_seconds = t.elapsed().as_secs_f64();
        let r_fluence: Vec<f64> = refs.iter().map(|r| r.fluence as f64).collect();
        let r_j: Vec<Vec<f64>> = (0..3).map(|v| refs.iter().map(|r| r.j[v] as f64).collect()).collect();
        let noise = |est: Vec<f64>, sd: Vec<f64>| {
            let norm = |v: &[f64]| v.iter().map(|x| x * x).sum::<f64>().sqrt();
            norm(&sd) / norm(&est).max(1e-30)
        };
        let mut reference_noise = [0.0; 4];
        reference_noise[0] = noise(r_fluence.clone(), refs.iter().map(|r| r.fluence_stderr as f64).collect());
        for v in 0..3 {
            reference_noise[v + 1] =
                noise(r_j[v].clone(), refs.iter().map(|r| r.j_stderr[v] as f64).collect());
        }
        let mut methods = Vec::new();
        for mode in [LightMode::Fast, LightMode::Converged, LightMode::PathTraced] {
            let t = Instant::now();
            let lit = light(&density, &Settings { mode, ..settings.clone() })?;
            let seconds = t.elapsed().as_secs_f64();
            let (_, sun) = &lit.components[0];
            let index = |c: &[usize; 3]| c[0] + n * (c[1] + n * c[2]);
            let k = super::sh::coefficient_count(s.bands);
            // δ-M counts the light scattered into the forward peak as
            // unscattered: it is in the beam e^{−τ'}, not in the diffuse
            // fluence, whose share of the cloud's own is e^{−τ'} − e^{−τ}.
            let truncation = settings.truncation();
            let fluence: Vec<f64> = cells
                .iter()
                .map(|c| {
                    let tau = sun.tau(index(c)) as f64;
                    let peak = (-tau).exp() - (-tau / truncation.extinction_scale() as f64).exp();
                    let k0 = sun.slot(index(c)).map_or(0.0, |s| sun.diffuse[k * s]);
                    (4.0 * std::f64::consts::PI).sqrt() * k0 as f64 + peak
                })
                .collect();
            let mut in_scattered = [0.0; 3];
            for (v, d) in views.iter().enumerate() {
                let a: Vec<f64> =
                    cells.iter().map(|c| sun.in_scattered(index(c), *d, &truncation) as f64).collect();
                in_scattered[v] = relative_rms(&a, &r_j[v]);
            }
            let iterations = lit.report.components[0].convergence.as_ref().map_or(1, |c| c.iterations);
            methods.push(MethodError {
                mode,
                seconds,
                iterations,
                fluence: relative_rms(&fluence, &r_fluence),
                in_scattered,
            });
        }
        out.push(CloudAccuracy {
            cloud: name,
            optical_diameter: tau as f64,
            voxels: cells.len(),
            reference_seconds,
            reference_noise,
            methods,
        });
    }
    Ok(out)
}

pub fn to_text(s: &AccuracySettings, results: &[CloudAccuracy]) -> String {
    let mut t = format!(
        "lighting accuracy against Monte Carlo ({} paths/voxel), {n}³ spheres, sun only, albedo {}, g {}, \
         {} bands, {} directions, delta-M {}\n\
         relative RMS error over cloud voxels; J views: -sun (lit side), across, +sun (into the sun)\n\n\
         | cloud | τ across | mode | time s | iterations | fluence | J(-sun) | J(across) | J(+sun) |\n\
         |-------|---------:|------|-------:|-----------:|--------:|--------:|----------:|--------:|\n",
        s.paths,
        s.albedo,
        s.g,
        s.bands,
        s.directions,
        if s.delta_m { "on" } else { "off" },
        n = s.size
    );
    for c in results {
        for m in &c.methods {
            t += &format!(
                "| {} | {} | {} | {:.3} | {} | {:.3} | {:.3} | {:.3} | {:.3} |\n",
                c.cloud,
                c.optical_diameter,
                m.mode.name(),
                m.seconds,
                m.iterations,
                m.fluence,
                m.in_scattered[0],
                m.in_scattered[1],
                m.in_scattered[2]
            );
        }
        t += &format!(
            "| {} | {} | reference | {:.3} | | {:.3} | {:.3} | {:.3} | {:.3} |\n",
            c.cloud,
            c.optical_diameter,
            c.reference_seconds,
            c.reference_noise[0],
            c.reference_noise[1],
            c.reference_noise[2],
            c.reference_noise[3]
        );
    }
    t + "(reference rows: the Monte Carlo estimate's own relative noise, from its standard errors)\n"
}
