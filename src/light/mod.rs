//! The light stage (section 5): per-voxel incident light as spherical
//! harmonics, from any density grid.
//!
//! - [`model`]: the light-transport model every method solves;
//! - [`sh`]: the SH toolkit (basis, projection, HG lobes, convolution);
//! - [`sweep`]: marching light through the grid slice by slice;
//! - [`fast`]: the paper's one-sweep model (eq 12–19);
//! - [`two_stream`]: a slab's two-stream reflectance, the fast mode's back-scatter;
//! - [`converged`]: multiple scattering iterated to a tolerance;
//! - [`diffusion`]: its diffusion correction, solved by multigrid-preconditioned CG;
//! - [`path_traced`]: the bake by Monte Carlo light tracing, to a noise target;
//! - [`tracking`]: its free flights, crossing empty bricks in one step;
//! - [`reference`]: a Monte Carlo path tracer of the same model, the
//!   brute-force reference for tests and the accuracy report;
//! - [`accuracy`]: `cumulus light-accuracy`, both modes against the reference;
//! - [`lit_grid`]: the lit-grid format, the stage's result as grids and
//!   metadata (and the only code that writes or reads them), and J(d);
//! - [`delta_m`]: the δ-M scaled medium every method and renderer uses;
//! - [`effects`]: the registry of lighting effects (names, when each is idle).
//!
//! `cumulus light` (a `.vdb` in, its SH grids out) is `cli/light.rs`.
//!
//! Light is solved per unit-white component (sun, sky zenith weight, sky
//! horizon weight; see [`model`]) and written as one set of SH grids per
//! component ([`lit_grid`] names them). The medium is grey, so a colour is
//! `sun_color·sh + sky_zenith·sky_zenith_sh + sky_horizon·sky_horizon_sh`
//! with the colours from the file's metadata: recolouring needs no relight.

pub mod accuracy;
pub mod converged;
pub mod delta_m;
pub mod diffusion;
pub mod effects;
pub mod fast;
pub mod lit_grid;
pub mod model;
pub mod monte_carlo;
pub mod path_traced;
pub mod sh;
pub mod sun_depth;
pub mod sweep;
pub mod tracking;
pub mod two_stream;

use std::time::Instant;

use anyhow::{ensure, Result};
use glam::Vec3;
use serde::Serialize;

use crate::grid::{Metadata, NamedGrid, ScalarGrid};
use crate::scene::{LightEffect, LightMode, Scene};
pub use effects::Effects;
use model::{Component, Environment, Medium};

/// One component's light: the diffuse SH coefficients per voxel
/// (`[voxel][k]`, everything but the unscattered sun) and the optical depth
/// to the sun (for the sun's own delta, `T_sun·Y(sun)`), for every voxel of
/// its grid or for the voxels `voxels` lists.
#[derive(Clone, Debug)]
pub struct Lit {
    pub diffuse: Vec<f32>,
    pub tau_sun: Vec<f32>,
    pub bands: usize,
    /// The sun's direction when this component holds the direct sun.
    pub sun: Option<Vec3>,
    /// The cells held, ascending (None: every cell of the grid). The light
    /// stage's result holds the voxels with medium: the light of clear air
    /// is never drawn (it scatters nothing) and never written.
    pub voxels: Option<Vec<usize>>,
}

impl Lit {
    /// Light held for every cell of its grid.
    pub fn new(diffuse: Vec<f32>, tau_sun: Vec<f32>, bands: usize, sun: Option<Vec3>) -> Lit {
        Lit { diffuse, tau_sun, bands, sun, voxels: None }
    }

    /// Where `cell`'s values are held, if they are.
    #[inline]
    pub fn slot(&self, cell: usize) -> Option<usize> {
        match &self.voxels {
            None => (cell < self.tau_sun.len()).then_some(cell),
            Some(v) => v.binary_search(&cell).ok(),
        }
    }

    /// Every held cell with its slot, in order.
    pub fn held(&self) -> impl Iterator<Item = (usize, usize)> + '_ {
        let all = self.voxels.is_none().then(|| 0..self.tau_sun.len());
        let listed = self.voxels.iter().flat_map(|v| v.iter().copied().enumerate().map(|(s, c)| (c, s)));
        all.into_iter().flatten().map(|c| (c, c)).chain(listed)
    }

    /// The optical depth to the sun at `cell` (infinite where no light is
    /// held: no medium there, so nothing it would light).
    pub fn tau(&self, cell: usize) -> f32 {
        self.slot(cell).map_or(f32::INFINITY, |s| self.tau_sun[s])
    }

    /// This light on every one of `cells` cells (0 where none is held).
    pub fn to_dense(&self, cells: usize) -> Lit {
        let Some(voxels) = &self.voxels else { return self.clone() };
        let k = sh::coefficient_count(self.bands);
        let (mut diffuse, mut tau_sun) = (vec![0.0; k * cells], vec![0.0; cells]);
        for (s, &c) in voxels.iter().enumerate() {
            diffuse[k * c..k * (c + 1)].copy_from_slice(&self.diffuse[k * s..k * (s + 1)]);
            tau_sun[c] = self.tau_sun[s];
        }
        Lit { diffuse, tau_sun, bands: self.bands, sun: self.sun, voxels: None }
    }

    /// All of the incident light's coefficients at `cell`: the diffuse
    /// ones plus the projected sun delta (0 where none is held).
    pub fn coefficients(&self, cell: usize, out: &mut [f32]) {
        let k = sh::coefficient_count(self.bands);
        let Some(slot) = self.slot(cell) else {
            out[..k].fill(0.0);
            return;
        };
        out[..k].copy_from_slice(&self.diffuse[k * slot..k * (slot + 1)]);
        if let Some(sun) = self.sun {
            lit_grid::add_beam(&mut out[..k], self.bands, sun, (-self.tau_sun[slot]).exp());
        }
    }

    /// The phase-weighted incident light `J(x, d)` towards an eye looking
    /// along `d`, per unit σs of the cloud itself: the sun's single scatter
    /// exact, the rest from SH with the whole truncated phase function
    /// ([`delta_m::Truncation::phase_zonal`]), clamped at 0 (SH lobes ring).
    pub fn in_scattered(&self, cell: usize, d: Vec3, truncation: &delta_m::Truncation) -> f32 {
        let k = sh::coefficient_count(self.bands);
        let Some(slot) = self.slot(cell) else { return 0.0 };
        let mut y = vec![0.0f32; k];
        sh::eval(self.bands, d, &mut y);
        sh::convolve(&mut y, &truncation.phase_zonal(self.bands));
        let diffuse: f32 = self.diffuse[k * slot..k * (slot + 1)].iter().zip(&y).map(|(c, y)| c * y).sum();
        let beam = self
            .sun
            .map_or(0.0, |s| (-self.tau_sun[slot]).exp() * model::henyey_greenstein(truncation.g, s.dot(d)));
        (diffuse + beam).max(0.0)
    }
}

/// Everything the light stage needs: the one form in which it reads a
/// scene's `[lighting]`, `[sun]`, `[sky]` and `[ground]` (the scene holds
/// them as written; [`Settings::from_scene`] and
/// [`Settings::from_scene_running`] are the only translations), or what a
/// caller lighting a grid without a scene sets itself.
#[derive(Clone, Debug, Serialize)]
pub struct Settings {
    pub effects: Effects,
    pub bands: usize,
    pub albedo: f32,
    pub g: f32,
    pub mode: LightMode,
    pub directions: usize,
    pub tolerance: f64,
    pub max_iterations: usize,
    /// Converged mode: write a result that did not converge (flagged in the
    /// report and metadata) instead of refusing it.
    pub allow_unconverged: bool,
    /// δ-M truncation for the SH bands ([`delta_m`]).
    pub delta_m: bool,
    pub threshold: f32,
    /// Unit vector towards the sun.
    #[serde(serialize_with = "serialize_vec3")]
    pub sun: Vec3,
    /// Sun colour × intensity, and the sky's colours (metadata only: the
    /// grids are for unit white light).
    pub sun_color: [f32; 3],
    pub sky_zenith: [f32; 3],
    pub sky_horizon: [f32; 3],
    pub ground_albedo: f32,
    /// Path-traced mode: when the bake stops, and its seed.
    pub bake: path_traced::BakeSettings,
}

fn serialize_vec3<S: serde::Serializer>(v: &Vec3, s: S) -> std::result::Result<S::Ok, S::Error> {
    v.to_array().serialize(s)
}

impl Settings {
    /// The settings for `scene`, with every effect `lighting.effects` lists.
    pub fn from_scene(scene: &Scene) -> Settings {
        Settings::from_scene_running(scene, |_| true)
    }

    /// The settings for `scene`, with those of its effects that `runs`
    /// keeps: in `cumulus run`, the plan's decision (an effect with nothing
    /// to light is skipped).
    pub fn from_scene_running(scene: &Scene, runs: impl Fn(LightEffect) -> bool) -> Settings {
        let lt = &scene.lighting;
        let f3 = |v: [f64; 3]| v.map(|c| c as f32);
        let effects: Vec<LightEffect> = lt.effects.iter().copied().filter(|e| runs(*e)).collect();
        Settings {
            effects: Effects::from_list(&effects),
            bands: lt.bands,
            albedo: lt.albedo as f32,
            g: lt.phase_g as f32,
            mode: lt.mode,
            directions: lt.directions,
            tolerance: lt.tolerance,
            max_iterations: lt.max_iterations,
            allow_unconverged: lt.allow_unconverged,
            delta_m: lt.delta_m,
            threshold: lt.threshold as f32,
            sun: Vec3::from(f3(scene.sun.direction)).normalize(),
            sun_color: f3(scene.sun.color).map(|c| c * scene.sun.intensity as f32),
            sky_zenith: f3(scene.sky.zenith),
            sky_horizon: f3(scene.sky.horizon),
            ground_albedo: scene.ground.albedo as f32,
            bake: path_traced::BakeSettings {
                noise: lt.noise,
                time_budget: lt.time_budget,
                max_photons: lt.max_photons,
                seed: scene.lattice.seed,
                of: lt.noise_of,
            },
        }
    }

    /// The linear RGB a component's unit-white light is scaled by.
    pub fn color(&self, component: Component) -> [f32; 3] {
        match component {
            Component::Sun => self.sun_color,
            Component::SkyZenith => self.sky_zenith,
            Component::SkyHorizon => self.sky_horizon,
        }
    }

    /// The light around the grid in linear RGB, as this stage assumes it,
    /// for renderers outside cumulus (the scene's glTF): the sky's zenith
    /// and horizon radiance (black without the sky effect) and the ground's
    /// uniform radiance below the horizon (black without the ground effect).
    pub fn surroundings(&self) -> Surroundings {
        let env = self.environment();
        let mut ground = [0.0f32; 3];
        for c in self.components() {
            let colour = self.color(c);
            let radiance = env.background(c, -Vec3::Z);
            for (g, k) in ground.iter_mut().zip(colour) {
                *g += k * radiance;
            }
        }
        let sky = |c: [f32; 3]| if self.effects.sky { c } else { [0.0; 3] };
        Surroundings { zenith: sky(self.sky_zenith), horizon: sky(self.sky_horizon), ground }
    }

    /// The components the effects call for.
    pub fn components(&self) -> Vec<Component> {
        let mut c = Vec::new();
        // The sun lights the cloud directly or through the ground.
        if self.effects.direct_sun || (self.effects.ground && self.sun.z > 0.0) {
            c.push(Component::Sun);
        }
        if self.effects.sky {
            c.extend([Component::SkyZenith, Component::SkyHorizon]);
        }
        c
    }

    /// The scaling of the medium the SH methods solve ([`delta_m`]).
    pub fn truncation(&self) -> delta_m::Truncation {
        delta_m::Truncation::new(self.albedo, self.g, self.bands, self.delta_m)
    }

    pub fn environment(&self) -> Environment {
        Environment { sun: self.sun, ground_albedo: self.effects.ground.then_some(self.ground_albedo) }
    }
}

/// See [`Settings::surroundings`]: above the horizon a direction ω sees
/// `zenith·ω_z + horizon·(1 − ω_z)`, below it `ground`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Surroundings {
    pub zenith: [f32; 3],
    pub horizon: [f32; 3],
    pub ground: [f32; 3],
}

#[derive(Clone, Debug, Serialize)]
pub struct ComponentReport {
    pub component: &'static str,
    pub seconds: f64,
    pub convergence: Option<converged::Convergence>,
    /// Path-traced mode: photons, events, the noise reached.
    pub bake: Option<path_traced::BakeReport>,
}

#[derive(Clone, Debug, Serialize)]
pub struct LightReport {
    pub dims: [usize; 3],
    pub bands: usize,
    pub mode: LightMode,
    pub directions: usize,
    pub active_voxels: usize,
    pub seconds: f64,
    /// The fast mode's sweep, all components at once (the converged mode
    /// starts from it).
    pub sweep_seconds: f64,
    /// Per component: the converged iteration's time (0 in fast mode).
    pub components: Vec<ComponentReport>,
    /// The most negative in-scattered radiance before clamping, relative to
    /// the same voxel's peak (over 32 view directions, active voxels), for
    /// the first component (the sun when it is lit): how much the SH lobes ring.
    pub worst_negative_lobe: f32,
    /// Converged mode: whether every component converged (false only with
    /// `allow_unconverged`; None in fast mode, which does not iterate).
    pub light_converged: Option<bool>,
}

impl LightReport {
    pub fn to_text(&self) -> String {
        let [x, y, z] = self.dims;
        let mut t = format!(
            "light {x}x{y}x{z}, {} bands, {} mode, {} directions, {} active voxels: {:.3} s\n",
            self.bands,
            self.mode.name(),
            self.directions,
            self.active_voxels,
            self.seconds
        );
        if self.mode != LightMode::PathTraced {
            t += &format!("  sweep        {:.3} s (every component at once)\n", self.sweep_seconds);
        }
        if let Some(b) = self.components.iter().find_map(|c| c.bake.as_ref()) {
            t += &format!(
                "  noise of the {} {:.2}% (RMS over {} voxels more than one optical depth from the sun; median {:.2}%, 90th percentile {:.2}%), stopped by {}\n",
                if b.noise_of == path_traced::NoiseOf::Light { "light in the scene's colours" } else { "worst component" },
                100.0 * b.light_noise,
                b.noise_voxels,
                100.0 * b.noise_median,
                100.0 * b.noise_p90,
                b.stopped_by
            );
        }
        for c in &self.components {
            if let Some(b) = &c.bake {
                t += &format!(
                    "  {:<12} {:.3} s, {} photons in {} batches, {} events, {} voxel crossings, its own noise {:.2}%{}\n",
                    c.component,
                    c.seconds,
                    b.photons,
                    b.batches,
                    b.events,
                    b.crossings,
                    100.0 * b.noise,
                    if b.cut_paths > 0 { format!(", {} paths cut at {} events", b.cut_paths, path_traced::MAX_EVENTS) } else { String::new() }
                );
            }
        }
        for c in self.components.iter().filter(|c| c.convergence.is_some()) {
            t += &format!("  {:<12} {:.3} s", c.component, c.seconds);
            if let Some(v) = &c.convergence {
                t += &format!(
                    ", {} iterations, last change {:.2e}, estimated error {:.2e} (rho {:.3}){}",
                    v.iterations,
                    v.residual,
                    v.estimated_error,
                    v.rho,
                    if v.converged {
                        ""
                    } else {
                        " — NOT converged (written because unconverged results are allowed)"
                    }
                );
            }
            t += "\n";
        }
        t + &format!(
            "  worst negative lobe of the in-scattered light: {:.1}% of its voxel's peak (clamped to 0)\n",
            100.0 * self.worst_negative_lobe
        )
    }
}

/// The light stage's result: one [`Lit`] per component.
pub struct IncidentLight {
    pub components: Vec<(Component, Lit)>,
    pub report: LightReport,
    pub settings: Settings,
}

/// The floats the light stage holds per voxel of the density it lights,
/// for the plan's memory estimate: SH coefficients of up to three light
/// components (twice over while converging), their output grids, and
/// optical depths and the density.
pub fn floats_per_voxel(lighting: &crate::scene::Lighting) -> u64 {
    let coeffs = 3 * (lighting.bands * lighting.bands) as u64;
    let converging = u64::from(lighting.mode == LightMode::Converged);
    coeffs * (2 + converging) + 4
}

/// Lights `density` (σt in 1/world-unit).
pub fn light(density: &ScalarGrid, settings: &Settings) -> Result<IncidentLight> {
    ensure!((1..=sh::MAX_BANDS).contains(&settings.bands), "SH bands must be 1..=8, got {}", settings.bands);
    if let Some(n) = density.data().iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
        let [i, j, k] = density.coords(n);
        anyhow::bail!(
            "the input density is negative or not finite at voxel ({i}, {j}, {k}) (index {n}): {}",
            density.data()[n]
        );
    }
    let start = Instant::now();
    // Only the cloud's box and one layer of clear air around it are lit:
    // light crossing clear air does not change (a test checks that cropping
    // leaves the light inside unchanged), and a cloud usually fills a small
    // part of its lattice.
    let window = CloudBox::of(density);
    let mut sigma = window.crop(density.data());
    // The path-traced bake traces the cloud itself (and expresses its
    // answer in the δ-M split the renderers draw); the sweeps solve the δ-M
    // scaled medium, whose beam's transmittance is then e^{−τ'} too.
    let cloud_sigma = (settings.mode == LightMode::PathTraced).then(|| sigma.clone());
    let truncation = settings.truncation();
    truncation.scale_extinction(&mut sigma);
    let medium = Medium {
        sigma_t: &sigma,
        dims: window.dims,
        voxel_size: density.voxel_size() as f32,
        albedo: truncation.albedo(),
        g: truncation.g(),
    };
    // The voxels whose light is kept: those with medium.
    let held: Vec<usize> = sigma.iter().enumerate().filter(|(_, s)| **s > 0.0).map(|(c, _)| c).collect();
    let env = settings.environment();
    let dirs = sh::Quadrature::fibonacci(settings.directions);
    let mut components = Vec::new();
    let mut reports = Vec::new();
    let wanted = settings.components();
    let t = Instant::now();
    // The sweep: the fast mode's answer and the converged mode's start; the
    // path-traced bake needs neither.
    let mut baked: Vec<Option<(Lit, path_traced::BakeReport)>> = wanted.iter().map(|_| None).collect();
    let swept: Vec<Option<Lit>> = match settings.mode {
        LightMode::Fast | LightMode::Converged => {
            let backward = match settings.mode {
                LightMode::Fast => fast::Backward::Reflected,
                _ => fast::Backward::Background,
            };
            fast::light(
                fast::Kernel::Sparse,
                backward,
                &medium,
                &env,
                &wanted,
                &settings.effects,
                settings.bands,
                &dirs,
            )
            .into_iter()
            .map(Some)
            .collect()
        }
        LightMode::PathTraced => {
            let cloud = Medium {
                sigma_t: cloud_sigma.as_deref().expect("kept for the bake"),
                albedo: settings.albedo,
                g: settings.g,
                ..medium
            };
            let colors: Vec<[f32; 3]> = wanted.iter().map(|&c| settings.color(c)).collect();
            let results = path_traced::bake(
                &cloud,
                &truncation,
                &env,
                &wanted,
                &colors,
                &settings.effects,
                settings.bands,
                &settings.bake,
            );
            for (slot, result) in baked.iter_mut().zip(results) {
                *slot = Some(result);
            }
            wanted.iter().map(|_| None).collect()
        }
    };
    let sweep_seconds = t.elapsed().as_secs_f64();
    let k = sh::coefficient_count(settings.bands);
    for ((component, lit), baked) in wanted.into_iter().zip(swept).zip(baked) {
        let t = Instant::now();
        let mut bake = None;
        let mut seconds = None;
        let (lit, convergence) = match (settings.mode, lit) {
            (LightMode::PathTraced, _) => {
                let (lit, report) = baked.expect("every component was baked");
                seconds = Some(report.seconds);
                bake = Some(report);
                (lit, None)
            }
            (_, None) => unreachable!("the sweep lit every component"),
            (LightMode::Fast, Some(lit)) => (lit, None),
            (LightMode::Converged, Some(lit)) => {
                let (lit, c) = converged::light(
                    &medium,
                    &env,
                    component,
                    &settings.effects,
                    settings.bands,
                    &dirs,
                    lit,
                    settings.tolerance,
                    settings.max_iterations,
                );
                if let Some(problem) = &c.problem {
                    if !c.usable || !settings.allow_unconverged {
                        let hint = if c.usable {
                            "raise lighting.max_iterations or the tolerance, or allow an unconverged result (lighting.allow_unconverged = true, --allow-unconverged)"
                        } else {
                            "the result is unusable, so it is not written even when unconverged results are allowed; lower the albedo or |g|, use more SH bands, or use mode fast"
                        };
                        anyhow::bail!(
                            "the converged lighting of the {} light {problem} after {} iterations: estimated error {:.2e}, tolerance {:e}; {hint}",
                            component.name(),
                            c.iterations,
                            c.estimated_error,
                            settings.tolerance
                        );
                    }
                }
                (lit, Some(c))
            }
        };
        // Every method keeps its arithmetic finite for finite input; a
        // non-finite value here is a bug, refused before anything is written.
        let lit = window.place(lit, &held);
        if let Some(n) = lit.diffuse.iter().position(|v| !v.is_finite()) {
            let cell = lit.voxels.as_ref().map_or(n / k, |v| v[n / k]);
            let [i, j, k] = density.coords(cell);
            anyhow::bail!(
                "internal error: the {} light's SH coefficient {} is not finite at voxel ({i}, {j}, {k})",
                component.name(),
                n % k
            );
        }
        reports.push(ComponentReport {
            component: component.name(),
            seconds: seconds.unwrap_or_else(|| t.elapsed().as_secs_f64()),
            convergence,
            bake,
        });
        components.push((component, lit));
    }
    let active: Vec<usize> =
        (0..density.data().len()).filter(|&n| density.data()[n] > settings.threshold).collect();
    let worst_negative_lobe =
        components.first().map(|(_, lit)| worst_negative_lobe(lit, &active, &truncation)).unwrap_or(0.0);
    let report = LightReport {
        dims: density.dims(),
        bands: settings.bands,
        mode: settings.mode,
        directions: settings.directions,
        active_voxels: active.len(),
        seconds: start.elapsed().as_secs_f64(),
        sweep_seconds,
        light_converged: (settings.mode == LightMode::Converged)
            .then(|| reports.iter().all(|r| r.convergence.as_ref().is_none_or(|c| c.converged))),
        components: reports,
        worst_negative_lobe,
    };
    Ok(IncidentLight { components, report, settings: settings.clone() })
}

/// The box of voxels with cloud, grown by one voxel of clear air and
/// clipped to the grid.
struct CloudBox {
    full: [usize; 3],
    lo: [usize; 3],
    dims: [usize; 3],
}

impl CloudBox {
    fn of(density: &ScalarGrid) -> CloudBox {
        let full = density.dims();
        let (mut lo, mut hi) = (full, [0; 3]);
        for (n, v) in density.data().iter().enumerate() {
            if *v > 0.0 {
                let c = density.coords(n);
                for a in 0..3 {
                    lo[a] = lo[a].min(c[a]);
                    hi[a] = hi[a].max(c[a]);
                }
            }
        }
        if lo[0] > hi[0] {
            // No cloud: one clear voxel stands for the grid.
            return CloudBox { full, lo: [0; 3], dims: [1; 3] };
        }
        let lo = lo.map(|v| v.saturating_sub(1));
        let dims = std::array::from_fn(|a| (hi[a] + 2).min(full[a]) - lo[a]);
        CloudBox { full, lo, dims }
    }

    /// Full-grid coordinates of cell `n` of the box.
    fn coords(&self, n: usize) -> [usize; 3] {
        let [nx, ny, _] = self.dims;
        [self.lo[0] + n % nx, self.lo[1] + (n / nx) % ny, self.lo[2] + n / (nx * ny)]
    }

    fn crop(&self, data: &[f32]) -> Vec<f32> {
        let [nx, ny, nz] = self.dims;
        let mut out = Vec::with_capacity(nx * ny * nz);
        for k in 0..nz {
            for j in 0..ny {
                let start = self.lo[0] + self.full[0] * ((j + self.lo[1]) + self.full[1] * (k + self.lo[2]));
                out.extend_from_slice(&data[start..start + nx]);
            }
        }
        out
    }

    /// A light on the box as the full grid's, holding the box's cells
    /// `held` (ascending): the cells a sparse light holds already, the ones
    /// taken from a dense one.
    fn place(&self, lit: Lit, held: &[usize]) -> Lit {
        let k = sh::coefficient_count(lit.bands);
        let lit = match lit.voxels {
            Some(_) => lit,
            None => Lit {
                diffuse: held.iter().flat_map(|&c| lit.diffuse[k * c..k * (c + 1)].iter().copied()).collect(),
                tau_sun: held.iter().map(|&c| lit.tau_sun[c]).collect(),
                voxels: Some(held.to_vec()),
                ..lit
            },
        };
        let to_grid = |c: usize| {
            let [i, j, k] = self.coords(c);
            i + self.full[0] * (j + self.full[1] * k)
        };
        Lit { voxels: lit.voxels.as_ref().map(|v| v.iter().map(|&c| to_grid(c)).collect()), ..lit }
    }
}

/// min/max of the unclamped in-scattered radiance over 32 view directions,
/// worst over `cells` (0 when nothing is negative).
fn worst_negative_lobe(lit: &Lit, cells: &[usize], truncation: &delta_m::Truncation) -> f32 {
    use rayon::prelude::*;
    let k = sh::coefficient_count(lit.bands);
    let views: Vec<lit_grid::ViewWeights> = sh::Quadrature::fibonacci(32)
        .directions
        .iter()
        .map(|&d| lit_grid::ViewWeights::new(lit.bands, truncation, lit.sun, d))
        .collect();
    cells
        .par_iter()
        .filter_map(|&cell| lit.slot(cell))
        .map(|slot| {
            let c = &lit.diffuse[k * slot..k * (slot + 1)];
            let t = (-lit.tau_sun[slot]).exp();
            let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
            for view in &views {
                let v = view.radiance(c, t);
                lo = lo.min(v);
                hi = hi.max(v);
            }
            if hi > 0.0 && lo < 0.0 {
                lo / hi
            } else {
                0.0
            }
        })
        .reduce(|| 0.0, f32::min)
}

impl IncidentLight {
    /// The SH grids of every component as they are written
    /// ([`lit_grid::LitGrids::into_grids`]).
    pub fn grids(&self, density: &ScalarGrid) -> Result<Vec<NamedGrid>> {
        Ok(lit_grid::LitGrids::from_lighting(density, self)?.into_grids())
    }

    /// File metadata describing the SH grids and how they were made
    /// ([`lit_grid::metadata`]).
    pub fn metadata(&self) -> Metadata {
        lit_grid::metadata(self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_surroundings_follow_the_effects() {
        use std::f32::consts::PI;
        let scene = Scene::default_scene();
        let s = Settings::from_scene(&scene);
        let all = s.surroundings();
        // Default scene: sun 8·(1, 0.97, 0.92) at sun_z = 0.87/|(0.4, −0.3, 0.87)|, ground 0.3.
        let sun_z = 0.87 / (0.4f32 * 0.4 + 0.3 * 0.3 + 0.87 * 0.87).sqrt();
        let e_red = 8.0 * sun_z + 0.10 * 2.0 * PI / 3.0 + 0.30 * PI / 3.0;
        assert!((all.ground[0] - 0.3 / PI * e_red).abs() < 1e-5, "{all:?}");
        assert_eq!((all.zenith, all.horizon), ([0.10, 0.16, 0.32], [0.30, 0.36, 0.45]));
        let without = |effect: &str| {
            let mut sc = scene.clone();
            sc.lighting.effects.retain(|e| e.name() != effect);
            Settings::from_scene(&sc).surroundings()
        };
        let no_sky = without("sky");
        assert_eq!((no_sky.zenith, no_sky.horizon), ([0.0; 3], [0.0; 3]));
        assert!((no_sky.ground[0] - 0.3 / PI * 8.0 * sun_z).abs() < 1e-5, "{no_sky:?}");
        assert_eq!(without("ground").ground, [0.0; 3]);
    }
}
