//! The lit-grid format: how a lit cloud is laid out as grids and file
//! metadata. This module is the only code that writes or reads it:
//! `cumulus light` and `cumulus run` write it ([`LitGrids::from_lighting`],
//! [`LitGrids::grids`], [`metadata`]), the renderers read it
//! ([`LitGrids::read`]) and take the sun's beam back out
//! ([`LitGrids::scattered`]), and the Blender script reads the same names
//! from the table [`python_table`] generates (a test keeps the two equal).
//! The grid names are also listed in `docs/conventions.md`.
//!
//! Beside the `density` grid (σt in 1/world unit) a lit file holds:
//!
//! - per light component (`sun`, `sky_zenith`, `sky_horizon`, as listed by
//!   the `sh_components` metadata), `bands²` grids `<prefix>sh_<k>` (the
//!   prefix is empty for the sun, `<component>_` otherwise): the SH
//!   coefficients of the component's whole incident light for unit white,
//!   the sun's unscattered beam `T·Y(sun)` included, so that a reader that
//!   knows nothing of the beam still gets all of the light;
//! - when the sun lights the cloud directly, `sun_transmittance`, the
//!   `T = e^{−τ}` to the sun, so that a renderer can scatter the beam with
//!   the exact phase function instead of its few-band projection (which goes
//!   negative backwards); the reader subtracts `T·Y(sun)` again;
//! - both hold the light where σt exceeds the light stage's threshold
//!   (`light_threshold`) and, in the file, one voxel into the air around it
//!   the mean of the cloud voxels each air voxel touches ([`Shell`]); 0
//!   elsewhere. A reader drops the shell again (it is for renderers that
//!   interpolate, not part of the light). The coefficients follow
//!   [`sh::BASIS`] (`sh_basis`).
//!
//! The metadata gives `sh_bands`, the medium (`albedo`, `phase_g`: the
//! cloud's own), the δ-M truncation the light was solved with
//! (`delta_m`, `delta_m_fraction` f: 0 or absent means none; see
//! [`super::delta_m`]: the coefficients and `sun_transmittance` are then those of
//! the scaled medium σt' = (1 − albedo·f)·σt), the
//! colours the unit-white components are scaled by (`sun_color`,
//! `sky_zenith`, `sky_horizon`), `sun_direction` and how the light was made
//! (`light_*`).
//!
//! The light a voxel scatters towards an eye looking along `d`, per unit
//! σs' = albedo'·σt' (the scaled medium's; σs without δ-M) and per component, is
//! `J(d) = ∫ p(ω·d) L_in(ω) dω = Σ_k ĝ_l·c_k·Y_k(d) + T·p(sun·d)/(1 − f)`, with `c`
//! the coefficients without the beam, ĝ_l = (g^l − f)/(1 − f) (Funk–Hecke
//! with the moments of δ-M's scaled lobe, [`Truncation::moments`]; g^l
//! without δ-M) and p the exact Henyey–Greenstein lobe of g: [`ViewWeights`].

use anyhow::{bail, ensure, Context, Result};
use glam::Vec3;

use super::delta_m::Truncation;
use super::model::Component;
use super::{sh, IncidentLight};
use crate::grid::ScalarGrid;
use crate::grid::{GridData, Meta, Metadata, NamedGrid};

/// The σt grid (1/world unit) every lit file holds.
pub const DENSITY: &str = crate::grid::names::DENSITY;
/// `e^{−τ}` to the sun per voxel.
pub const SUN_TRANSMITTANCE: &str = "sun_transmittance";
/// What the name of every coefficient grid contains: `<prefix>sh_<k>`.
pub const COEFFICIENT: &str = "sh_";

/// The metadata keys of a lit file.
pub mod key {
    pub const BANDS: &str = "sh_bands";
    pub const BASIS: &str = "sh_basis";
    pub const COMPONENTS: &str = "sh_components";
    pub const RECOLOR: &str = "sh_recolor";
    pub const SUN_DIRECTION: &str = "sun_direction";
    pub const SUN_COLOR: &str = "sun_color";
    pub const SKY_ZENITH: &str = "sky_zenith";
    pub const SKY_HORIZON: &str = "sky_horizon";
    pub const ALBEDO: &str = "albedo";
    pub const PHASE_G: &str = "phase_g";
    pub const DELTA_M: &str = "delta_m";
    pub const DELTA_M_FRACTION: &str = "delta_m_fraction";
    pub const LIGHT_MODE: &str = "light_mode";
    pub const LIGHT_THRESHOLD: &str = "light_threshold";
    pub const LIGHT_DIRECTIONS: &str = "light_directions";
    pub const LIGHT_ITERATIONS: &str = "light_iterations";
    pub const LIGHT_RESIDUAL: &str = "light_residual";
    pub const LIGHT_CONVERGED: &str = "light_converged";
    pub const LIGHT_WORST_NEGATIVE_LOBE: &str = "light_worst_negative_lobe";
    /// Path-traced mode: the noise the bake stopped at, what it was judged
    /// on, and per component `light_<component>_{photons,events,seconds,noise}`.
    pub const LIGHT_NOISE: &str = "light_noise";
    pub const LIGHT_NOISE_OF: &str = "light_noise_of";
}

/// Every component a file can hold.
const COMPONENTS: [Component; 3] = [Component::Sun, Component::SkyZenith, Component::SkyHorizon];

/// The component whose coefficients hold the beam.
const BEAM_COMPONENT: Component = Component::Sun;
/// What a file without `sh_components` is taken to hold.
const DEFAULT_COMPONENT: Component = Component::Sun;

/// The prefix of a component's coefficient grids.
fn prefix(component: &str) -> String {
    if component == BEAM_COMPONENT.name() {
        String::new()
    } else {
        format!("{component}_")
    }
}

/// The grid of coefficient `k` of the component named `component`.
pub fn coefficient_grid(component: &str, k: usize) -> String {
    format!("{}{COEFFICIENT}{k}", prefix(component))
}

/// The metadata key of a component's colour.
pub fn color_key(component: Component) -> &'static str {
    match component {
        Component::Sun => key::SUN_COLOR,
        Component::SkyZenith => key::SKY_ZENITH,
        Component::SkyHorizon => key::SKY_HORIZON,
    }
}

/// Whether a file holds SH coefficients (has been lit), judged by a grid's name.
pub fn is_coefficient_grid(name: &str) -> bool {
    name.contains(COEFFICIENT)
}

/// Whether a grid of a file is part of the cloud's light (what a reader
/// loads beside the density).
pub fn is_light_grid(name: &str) -> bool {
    is_coefficient_grid(name) || name == SUN_TRANSMITTANCE
}

/// One light component's coefficient volumes.
#[derive(Clone, Debug)]
pub struct LightVolumes {
    /// `sun`, `sky_zenith` or `sky_horizon`.
    pub name: String,
    /// Linear RGB the unit-white coefficients are scaled by.
    pub color: [f32; 3],
    /// One volume per SH coefficient k, on the σt grid.
    pub coefficients: Vec<ScalarGrid>,
}

/// The sun's unscattered light, kept apart from the SH coefficients so
/// that it is scattered with the exact phase function.
#[derive(Clone, Debug)]
pub struct DirectSun {
    /// Towards the sun.
    pub direction: Vec3,
    pub color: [f32; 3],
    /// e^{−τ} to the sun per voxel, on the σt grid.
    pub transmittance: ScalarGrid,
}

/// A lit cloud's light as a file holds it (see the module doc): the `sun`
/// light's coefficients include the beam `T·Y(sun)` whenever `sun` is
/// present.
#[derive(Clone, Debug)]
pub struct LitGrids {
    pub bands: usize,
    /// The cloud's albedo and g, and the δ-M truncation the light was solved with.
    pub truncation: Truncation,
    /// In `sh_components` order.
    pub lights: Vec<LightVolumes>,
    pub sun: Option<DirectSun>,
    /// The air around the cloud that the written grids extend the light
    /// into (None for light read from a file: the reader drops it).
    pub shell: Option<Shell>,
}

/// A lit cloud's light as renderers scatter it: the `sun` light's
/// coefficients hold only its scattered light, and `sun` the beam.
#[derive(Clone, Debug)]
pub struct Scattered {
    pub lights: Vec<LightVolumes>,
    pub sun: Option<DirectSun>,
}

/// `Y_k(sun)` for k < bands²: the beam's coefficients per unit transmittance.
fn beam_basis(bands: usize, sun: Vec3) -> [f32; 64] {
    let mut y = [0.0f32; 64];
    sh::eval(bands, sun, &mut y);
    y
}

/// `c_k += T·Y_k(sun)`: the beam into one voxel's coefficients.
pub fn add_beam(coefficients: &mut [f32], bands: usize, sun: Vec3, transmittance: f32) {
    let y = beam_basis(bands, sun);
    coefficients.iter_mut().zip(&y).for_each(|(c, y)| *c += transmittance * y);
}

/// The sun's direction as a reader takes it from `sun_direction`: normalised
/// again.
fn sun_direction(v: [f32; 3], source: &str) -> Result<Vec3> {
    let direction = Vec3::from_array(v).normalize();
    ensure!(direction.is_finite(), "{source}: metadata '{}' is not a direction", key::SUN_DIRECTION);
    Ok(direction)
}

/// The voxels of clear air (σt at most the threshold) that touch the cloud,
/// each with the cloud voxels among its 26 neighbours.
///
/// Why: renderers that interpolate grids (Cycles, and most DCC tools) blend
/// an edge voxel's light with its neighbour's; were the air's light 0 there,
/// the emission σs·J would fall off as the product of two fading ramps at
/// every edge, and a baked cloud would read dark. Measured on
/// `examples/single_cloud.toml` (path-traced light, `cumulus compare`):
/// Cycles rendering the baked light was −13.8% on the cloud's mean against
/// Cycles path-traced without the shell, +1.6% with it. Only the written
/// grids hold it: cumulus's own renderers draw the light in memory as the
/// light stage made it (and a reader drops the shell again), so that the
/// ray-marched reference keeps rendering the field the Fourier preview
/// integrates.
#[derive(Clone, Debug)]
pub struct Shell {
    voxels: Vec<usize>,
    /// Per shell voxel, its range in `neighbours`.
    starts: Vec<usize>,
    neighbours: Vec<usize>,
}

impl Shell {
    pub fn of(density: &ScalarGrid, threshold: f32) -> Shell {
        let [nx, ny, nz] = density.dims();
        let data = density.data();
        let cloud = |n: usize| data[n] > threshold;
        let mut touched = vec![false; data.len()];
        for (n, _) in data.iter().enumerate().filter(|(n, _)| cloud(*n)) {
            for_neighbours(density.coords(n), [nx, ny, nz], |m| touched[m] |= !cloud(m));
        }
        let (mut voxels, mut starts, mut neighbours) = (Vec::new(), vec![0], Vec::new());
        for n in (0..data.len()).filter(|&n| touched[n]) {
            for_neighbours(density.coords(n), [nx, ny, nz], |m| {
                if cloud(m) {
                    neighbours.push(m)
                }
            });
            voxels.push(n);
            starts.push(neighbours.len());
        }
        Shell { voxels, starts, neighbours }
    }

    /// Sets each shell voxel of `values` (on the density's lattice) to the
    /// mean of its cloud neighbours.
    pub fn fill(&self, values: &mut [f32]) {
        for (i, &n) in self.voxels.iter().enumerate() {
            let around = &self.neighbours[self.starts[i]..self.starts[i + 1]];
            values[n] = around.iter().map(|&m| values[m]).sum::<f32>() / around.len() as f32;
        }
    }
}

/// Calls `f` with the index of every one of the 26 neighbours of `c` inside `dims`.
fn for_neighbours(c: [usize; 3], dims: [usize; 3], mut f: impl FnMut(usize)) {
    for dz in -1i64..=1 {
        for dy in -1i64..=1 {
            for dx in -1i64..=1 {
                let q = [c[0] as i64 + dx, c[1] as i64 + dy, c[2] as i64 + dz];
                if (dx, dy, dz) == (0, 0, 0) || (0..3).any(|a| q[a] < 0 || q[a] >= dims[a] as i64) {
                    continue;
                }
                f(q[0] as usize + dims[0] * (q[1] as usize + dims[1] * q[2] as usize));
            }
        }
    }
}

impl LitGrids {
    /// The light stage's result on `density`'s lattice, as it is written.
    pub fn from_lighting(density: &ScalarGrid, lighting: &IncidentLight) -> Result<LitGrids> {
        let s = &lighting.settings;
        let k_count = sh::coefficient_count(s.bands);
        let cells = density.data().len();
        let on_lattice =
            |data| ScalarGrid::from_vec(density.dims(), density.voxel_size(), density.origin(), data);
        let mut lights = Vec::new();
        let mut sun = None;
        let shell = Shell::of(density, s.threshold);
        for (component, lit) in &lighting.components {
            let mut data = vec![vec![0.0f32; cells]; k_count];
            let sun_basis = lit.sun.map_or([0.0f32; 64], |d| beam_basis(lit.bands, d));
            let mut t = vec![0.0f32; if lit.sun.is_some() { cells } else { 0 }];
            for (n, slot) in lit.held() {
                if density.data()[n] > s.threshold {
                    // As `add_beam`, with the sun's basis computed once.
                    let tn = if lit.sun.is_some() { (-lit.tau_sun[slot]).exp() } else { 0.0 };
                    for (k, d) in data.iter_mut().enumerate() {
                        d[n] = lit.diffuse[k_count * slot + k] + tn * sun_basis[k];
                    }
                    if let Some(v) = t.get_mut(n) {
                        *v = tn;
                    }
                }
            }
            let coefficients = data.into_iter().map(on_lattice).collect::<Result<Vec<_>>>()?;
            let color = match component {
                Component::Sun => s.sun_color,
                Component::SkyZenith => s.sky_zenith,
                Component::SkyHorizon => s.sky_horizon,
            };
            if lit.sun.is_some() {
                // The direction a reader of the written metadata would see.
                let direction = sun_direction(s.sun.to_array(), "the light settings")?;
                sun = Some(DirectSun { direction, color, transmittance: on_lattice(t)? });
            }
            lights.push(LightVolumes { name: component.name().to_string(), color, coefficients });
        }
        Ok(LitGrids { bands: s.bands, truncation: s.truncation(), lights, sun, shell: Some(shell) })
    }

    /// The grids as they are written: every light's coefficients, the sun's
    /// followed by `sun_transmittance`, with the light extended into the
    /// [`Shell`].
    pub fn grids(&self) -> Vec<NamedGrid> {
        self.clone().into_grids()
    }

    /// [`LitGrids::grids`], without copying the volumes.
    pub fn into_grids(self) -> Vec<NamedGrid> {
        let LitGrids { lights, mut sun, shell, .. } = self;
        let extend = |mut grid: ScalarGrid| {
            if let Some(shell) = &shell {
                shell.fill(grid.data_mut());
            }
            grid
        };
        let mut out = Vec::new();
        for light in lights {
            let beam = if light.name == BEAM_COMPONENT.name() { sun.take() } else { None };
            for (k, c) in light.coefficients.into_iter().enumerate() {
                out.push(NamedGrid::fog(&coefficient_grid(&light.name, k), extend(c)));
            }
            if let Some(sun) = beam {
                out.push(NamedGrid::fog(SUN_TRANSMITTANCE, extend(sun.transmittance)));
            }
        }
        out
    }

    /// Reads the light of a cloud of σt `sigma_t` from its grids (any
    /// others are ignored) and metadata; `source` names where they came from
    /// in errors.
    pub fn read(
        sigma_t: &ScalarGrid,
        grids: Vec<NamedGrid>,
        meta: &Metadata,
        source: &str,
    ) -> Result<LitGrids> {
        let bands = float(meta, key::BANDS, source)? as usize;
        ensure!(
            (1..=sh::MAX_BANDS).contains(&bands),
            "{source}: {} {bands} outside 1..={}",
            key::BANDS,
            sh::MAX_BANDS
        );
        let names = match meta.get(key::COMPONENTS) {
            Some(Meta::String(s)) => s.split_whitespace().map(str::to_string).collect::<Vec<_>>(),
            _ => vec![DEFAULT_COMPONENT.name().to_string()],
        };
        let mut grids: Vec<Option<NamedGrid>> = grids.into_iter().map(Some).collect();
        let mut lights = Vec::new();
        for name in names {
            let Some(component) = COMPONENTS.into_iter().find(|c| c.name() == name) else {
                bail!("{source}: unknown light component '{name}' in {}", key::COMPONENTS);
            };
            let color = vec3(meta, color_key(component), source)?;
            let mut coefficients = Vec::new();
            for k in 0..sh::coefficient_count(bands) {
                let want = coefficient_grid(&name, k);
                let grid = grids
                    .iter_mut()
                    .find(|g| g.as_ref().is_some_and(|g| g.name == want))
                    .and_then(Option::take)
                    .with_context(|| {
                        format!("{source}: grid '{want}' is missing ({} = {bands})", key::BANDS)
                    })?;
                let GridData::Scalar(grid) = grid.data else {
                    bail!("{source}: grid '{want}' is not a scalar grid");
                };
                ensure!(
                    grid.dims() == sigma_t.dims() && grid.origin() == sigma_t.origin(),
                    "{source}: grid '{want}' does not cover the density grid's voxels"
                );
                if let Some(n) = grid.data().iter().position(|v| !v.is_finite()) {
                    let [i, j, k] = grid.coords(n);
                    bail!("{source}: grid '{want}' is not finite at voxel ({i}, {j}, {k})");
                }
                coefficients.push(grid);
            }
            lights.push(LightVolumes { name, color, coefficients });
        }
        let truncation = truncation_of(meta, source)?;
        if let Some(n) = sigma_t.data().iter().position(|v| !v.is_finite() || *v < 0.0) {
            let [i, j, k] = sigma_t.coords(n);
            bail!("{source}: density is negative or not finite at voxel ({i}, {j}, {k})");
        }
        // The beam is kept apart only for a file that has the sun's light.
        let mut sun = None;
        let transmittance =
            grids.iter_mut().find(|g| g.as_ref().is_some_and(|g| g.name == SUN_TRANSMITTANCE));
        if let (Some(Some(t)), Some(light)) =
            (transmittance.map(Option::take), lights.iter().find(|l| l.name == BEAM_COMPONENT.name()))
        {
            let GridData::Scalar(t) = t.data else {
                bail!("{source}: grid '{SUN_TRANSMITTANCE}' is not scalar")
            };
            ensure!(
                t.dims() == sigma_t.dims() && t.origin() == sigma_t.origin(),
                "{source}: grid '{SUN_TRANSMITTANCE}' does not cover the density grid's voxels"
            );
            let direction = sun_direction(vec3(meta, key::SUN_DIRECTION, source)?, source)?;
            sun = Some(DirectSun { direction, color: light.color, transmittance: t });
        }
        // The shell is dropped: the light is where σt exceeds the threshold
        // the file was lit with (files without one have no shell).
        if let Some(Meta::Float(threshold)) = meta.get(key::LIGHT_THRESHOLD) {
            let threshold = *threshold as f32;
            let volumes = lights.iter_mut().flat_map(|l| l.coefficients.iter_mut());
            for grid in volumes.chain(sun.iter_mut().map(|s| &mut s.transmittance)) {
                for (v, sigma) in grid.data_mut().iter_mut().zip(sigma_t.data()) {
                    if *sigma <= threshold {
                        *v = 0.0;
                    }
                }
            }
        }
        Ok(LitGrids { bands, truncation, lights, sun, shell: None })
    }

    /// The light with the beam taken back out of the sun's coefficients
    /// (`c − T·Y(sun)`), as the renderers scatter it.
    pub fn scattered(self) -> Scattered {
        let LitGrids { bands, mut lights, sun, .. } = self;
        if let (Some(sun), Some(light)) = (&sun, lights.iter_mut().find(|l| l.name == BEAM_COMPONENT.name()))
        {
            let mut y = vec![0.0f32; sh::coefficient_count(bands)];
            sh::eval(bands, sun.direction, &mut y);
            for (c, yk) in light.coefficients.iter_mut().zip(&y) {
                c.data_mut().iter_mut().zip(sun.transmittance.data()).for_each(|(c, t)| *c -= t * yk);
            }
        }
        Scattered { lights, sun }
    }
}

fn float(meta: &Metadata, key: &str, file: &str) -> Result<f64> {
    match meta.get(key) {
        Some(Meta::Float(v)) => Ok(*v),
        Some(Meta::Int(v)) => Ok(*v as f64),
        _ => {
            bail!("{file}: metadata '{key}' (a number) is missing; light the file with `cumulus light` first")
        }
    }
}

fn vec3(meta: &Metadata, key: &str, file: &str) -> Result<[f32; 3]> {
    match meta.get(key) {
        Some(Meta::Vec3(v)) => Ok(v.map(|c| c as f32)),
        _ => bail!("{file}: metadata '{key}' (a vec3) is missing; light the file with `cumulus light` first"),
    }
}

/// The file metadata describing the light stage's grids and how they were made.
pub fn metadata(lighting: &IncidentLight) -> Metadata {
    let s = &lighting.settings;
    let r = &lighting.report;
    let mut m = Metadata::new();
    let v3 = |v: [f32; 3]| Meta::Vec3(v.map(|c| c as f64));
    m.insert(key::BANDS.into(), Meta::Int(s.bands as i64));
    m.insert(key::BASIS.into(), Meta::String(sh::BASIS.into()));
    let names: Vec<&str> = lighting.components.iter().map(|(c, _)| c.name()).collect();
    m.insert(key::COMPONENTS.into(), Meta::String(names.join(" ")));
    m.insert(
        key::RECOLOR.into(),
        Meta::String(
            "grids are for unit white light: rgb = sun_color*sh_k + sky_zenith*sky_zenith_sh_k + \
             sky_horizon*sky_horizon_sh_k"
                .into(),
        ),
    );
    m.insert(key::SUN_DIRECTION.into(), v3(s.sun.to_array()));
    m.insert(key::SUN_COLOR.into(), v3(s.sun_color));
    m.insert(key::SKY_ZENITH.into(), v3(s.sky_zenith));
    m.insert(key::SKY_HORIZON.into(), v3(s.sky_horizon));
    m.insert(key::ALBEDO.into(), Meta::Float(s.albedo as f64));
    m.insert(key::PHASE_G.into(), Meta::Float(s.g as f64));
    let truncation = s.truncation();
    m.insert(key::DELTA_M.into(), Meta::Bool(truncation.is_on()));
    m.insert(key::DELTA_M_FRACTION.into(), Meta::Float(truncation.fraction as f64));
    m.insert(key::LIGHT_MODE.into(), Meta::String(s.mode.name().into()));
    m.insert(key::LIGHT_DIRECTIONS.into(), Meta::Int(s.directions as i64));
    m.insert(key::LIGHT_THRESHOLD.into(), Meta::Float(s.threshold as f64));
    let conv = r.components.iter().filter_map(|c| c.convergence.as_ref());
    let iterations = conv.clone().map(|c| c.iterations).max().unwrap_or(0);
    let residual = conv.clone().map(|c| c.residual).fold(0.0, f64::max);
    m.insert(key::LIGHT_ITERATIONS.into(), Meta::Int(iterations as i64));
    m.insert(key::LIGHT_RESIDUAL.into(), Meta::Float(residual));
    if let Some(c) = r.light_converged {
        m.insert(key::LIGHT_CONVERGED.into(), Meta::Bool(c));
    }
    m.insert(key::LIGHT_WORST_NEGATIVE_LOBE.into(), Meta::Float(r.worst_negative_lobe as f64));
    for c in &r.components {
        let Some(b) = &c.bake else { continue };
        m.insert(key::LIGHT_NOISE.into(), Meta::Float(b.light_noise));
        m.insert(key::LIGHT_NOISE_OF.into(), Meta::String(b.noise_of.name().into()));
        let name = |what: &str| format!("light_{}_{what}", c.component);
        m.insert(name("photons"), Meta::Int(b.photons as i64));
        m.insert(name("events"), Meta::Int(b.events as i64));
        m.insert(name("seconds"), Meta::Float(b.seconds));
        m.insert(name("noise"), Meta::Float(b.noise));
    }
    m
}

/// The cloud's albedo, g and δ-M fraction, from a lit file's metadata
/// (files from other tools, and cumulus before δ-M, have no fraction).
pub fn truncation_of(meta: &Metadata, source: &str) -> Result<Truncation> {
    let albedo = float(meta, key::ALBEDO, source)? as f32;
    let g = float(meta, key::PHASE_G, source)? as f32;
    ensure!((0.0..=1.0).contains(&albedo), "{source}: {} {albedo} outside 0..=1", key::ALBEDO);
    ensure!(g.abs() < 1.0, "{source}: {} {g} outside (-1, 1)", key::PHASE_G);
    // Files from other tools (and cumulus before δ-M) have none.
    let fraction = match meta.get(key::DELTA_M_FRACTION) {
        None => 0.0,
        Some(_) => float(meta, key::DELTA_M_FRACTION, source)? as f32,
    };
    ensure!(
        (0.0..1.0).contains(&fraction) && fraction <= g.abs(),
        "{source}: {} {fraction} outside 0..=|{}| ({g})",
        key::DELTA_M_FRACTION,
        key::PHASE_G
    );
    Ok(Truncation { albedo, g, fraction })
}

/// `χ'_l·Y_k(d)` for every coefficient k: the weight of coefficient k in
/// J(d) for an eye looking along the unit vector `d` (χ'_l the moments of
/// δ-M's scaled phase function, [`Truncation::moments`]).
pub fn coefficient_weights(bands: usize, truncation: &Truncation, d: Vec3) -> Vec<f32> {
    let mut y = vec![0.0f32; sh::coefficient_count(bands)];
    sh::eval(bands, d, &mut y);
    for (l, m) in truncation.moments(bands).into_iter().enumerate() {
        y[l * l..(l + 1) * (l + 1)].iter_mut().for_each(|c| *c *= m);
    }
    y
}

/// `p(sun·d)/(1 − f)`: the beam's weight in J(d), per unit transmittance
/// ([`Truncation::beam_weight`]).
pub fn beam_weight(truncation: &Truncation, sun: Vec3, d: Vec3) -> f32 {
    truncation.beam_weight(sun, d)
}

/// The weights of J(d) for one view direction `d` (a unit vector).
#[derive(Clone, Debug)]
pub struct ViewWeights {
    /// [`coefficient_weights`].
    pub coefficients: Vec<f32>,
    /// [`beam_weight`], when the beam is kept apart.
    pub beam: Option<f32>,
}

impl ViewWeights {
    pub fn new(bands: usize, truncation: &Truncation, sun: Option<Vec3>, d: Vec3) -> ViewWeights {
        ViewWeights {
            coefficients: coefficient_weights(bands, truncation, d),
            beam: sun.map(|s| beam_weight(truncation, s, d)),
        }
    }

    /// J(d) at a voxel from its coefficients without the beam and its
    /// transmittance to the sun; not clamped (SH lobes ring below 0).
    pub fn radiance(&self, coefficients: &[f32], transmittance: f32) -> f32 {
        let sh: f32 = coefficients.iter().zip(&self.coefficients).map(|(a, b)| a * b).sum();
        sh + self.beam.map_or(0.0, |p| transmittance * p)
    }
}

/// The Blender script's copy of the format's names, a Python dict literal
/// that `blender/cumulus_blender.py` holds verbatim (a test checks it).
pub fn python_table() -> String {
    let q = |s: &str| format!("{s:?}");
    let mut t = String::from("LIT_GRID = {\n");
    for (name, value) in [
        ("density", DENSITY),
        ("sun_transmittance", SUN_TRANSMITTANCE),
        ("coefficient", COEFFICIENT),
        ("bands", key::BANDS),
        ("components", key::COMPONENTS),
        ("default_components", DEFAULT_COMPONENT.name()),
        ("beam_component", BEAM_COMPONENT.name()),
        ("albedo", key::ALBEDO),
        ("phase_g", key::PHASE_G),
        ("delta_m_fraction", key::DELTA_M_FRACTION),
        ("sun_direction", key::SUN_DIRECTION),
        ("sun_color", key::SUN_COLOR),
    ] {
        t += &format!("    {}: {},\n", q(name), q(value));
    }
    t += "    # per light component: (its grids' name prefix, its colour's metadata key)\n";
    t += "    \"component\": {\n";
    for c in COMPONENTS {
        t += &format!("        {}: ({}, {}),\n", q(c.name()), q(&prefix(c.name())), q(color_key(c)));
    }
    t + "    },\n}\n"
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_blender_script_holds_the_table_of_names() {
        let script = include_str!("../../blender/cumulus_blender.py");
        let table = python_table();
        assert!(
            script.contains(&table),
            "blender/cumulus_blender.py must hold the lit-grid table exactly as light::lit_grid generates it:\n{table}"
        );
    }

    #[test]
    fn the_shell_holds_the_mean_of_the_cloud_voxels_it_touches() {
        // Two cloud voxels side by side in a 4×3×3 grid.
        let mut sigma = vec![0.0f32; 36];
        let at = |i: usize, j: usize, k: usize| i + 4 * (j + 3 * k);
        sigma[at(1, 1, 1)] = 1.0;
        sigma[at(2, 1, 1)] = 2.0;
        let density = ScalarGrid::from_vec([4, 3, 3], 1.0, [0.0; 3], sigma).unwrap();
        let mut light = vec![0.0f32; 36];
        light[at(1, 1, 1)] = 3.0;
        light[at(2, 1, 1)] = 5.0;
        Shell::of(&density, 0.0).fill(&mut light);
        assert_eq!((light[at(1, 1, 1)], light[at(2, 1, 1)]), (3.0, 5.0), "cloud voxels keep their light");
        assert_eq!(light[at(0, 0, 0)], 3.0, "touches only (1, 1, 1)");
        assert_eq!(light[at(3, 2, 2)], 5.0, "touches only (2, 1, 1)");
        assert_eq!(light[at(1, 0, 1)], 4.0, "touches both");
        // Every voxel of this grid touches the cloud.
        assert!(light.iter().all(|v| *v > 0.0));
    }

    #[test]
    fn grid_names_follow_the_component() {
        assert_eq!(coefficient_grid("sun", 3), "sh_3");
        assert_eq!(coefficient_grid("sky_zenith", 0), "sky_zenith_sh_0");
        assert!(COMPONENTS.iter().all(|c| is_light_grid(&coefficient_grid(c.name(), 8))));
        assert!(is_light_grid(SUN_TRANSMITTANCE) && !is_light_grid(DENSITY));
    }
}
