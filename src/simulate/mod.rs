//! The simulate stage: clouds grown on a Coupled Map Lattice (section 4).
//!
//! Each cell holds velocity (cells per step), water vapour and cloud water
//! (g/kg) and potential temperature (°C; see [`atmosphere`]). One step runs
//! the ground sources and then each effect the plan selected, in the order
//! viscosity & pressure → buoyancy → advection → vapour diffusion → thermal
//! diffusion → phase transition. An effect that is not selected is not called
//! at all; its counter and timer stay at zero.
//!
//! Boundaries: heat and vapour enter through the bottom layer; every face of
//! the lattice (ground, top, sides) is a wall with zero normal velocity and
//! zero flux of heat and water (diffusion's neighbours outside the lattice
//! are the cell itself; advection's back-trace is clamped inside).
//!
//! Every operator writes each cell from its inputs alone, slabs in parallel,
//! with sums in a fixed order: results are bit-identical for any number of
//! threads.

pub mod advection;
pub mod atmosphere;
pub mod buoyancy;
pub mod diffusion;
pub mod phase;
pub mod sources;
pub mod terrain;
pub mod velocity;

use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use rayon::prelude::*;
use serde::Serialize;

use crate::grid::{check_allocation, Grid, ScalarGrid, VectorGrid};
use crate::scene::{Scene, SimEffect};
use atmosphere::Profile;
use sources::Ground;

/// The lattice's state.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub velocity: Vec<[f32; 3]>,
    pub vapor: Vec<f32>,
    pub water: Vec<f32>,
    pub theta: Vec<f32>,
}

impl State {
    /// At rest in the ambient atmosphere.
    fn ambient(dims: [usize; 3], profile: &Profile) -> State {
        let slab = dims[0] * dims[1];
        let n = slab * dims[2];
        let layer = |f: &[f32]| (0..n).map(|i| f[i / slab]).collect::<Vec<f32>>();
        State {
            velocity: vec![[0.0; 3]; n],
            vapor: layer(&profile.vapor),
            water: vec![0.0; n],
            theta: layer(&profile.theta),
        }
    }

    /// Total vapour + cloud water (g/kg summed over cells), summed per slab
    /// and then over slabs in order, so it does not depend on threads.
    pub fn total_water(&self, dims: [usize; 3]) -> f64 {
        let slab = dims[0] * dims[1];
        let per_slab: Vec<f64> = self
            .vapor
            .par_chunks(slab)
            .zip(self.water.par_chunks(slab))
            .map(|(v, w)| v.iter().zip(w).map(|(a, b)| *a as f64 + *b as f64).sum())
            .collect();
        per_slab.iter().sum()
    }

    /// Semi-Lagrangian advection does not conserve mass where the flow
    /// converges or diverges; scaling vapour and cloud water by one factor
    /// restores the total (keeping them non-negative).
    fn restore_water(&mut self, total: f64, dims: [usize; 3]) {
        let now = self.total_water(dims);
        if now > 0.0 && total > 0.0 {
            let f = (total / now) as f32;
            self.vapor.par_iter_mut().chain(self.water.par_iter_mut()).for_each(|w| *w *= f);
        }
    }

    /// The first cell that is not finite or has negative water, if any.
    fn first_bad(&self) -> Option<(usize, &'static str)> {
        let why = |n: usize| -> Option<&'static str> {
            if !self.velocity[n].iter().all(|c| c.is_finite()) {
                Some("velocity is not finite")
            } else if !self.theta[n].is_finite() {
                Some("temperature is not finite")
            } else if !(self.vapor[n] >= 0.0 && self.vapor[n].is_finite()) {
                Some("vapour is negative or not finite")
            } else if !(self.water[n] >= 0.0 && self.water[n].is_finite()) {
                Some("cloud water is negative or not finite")
            } else {
                None
            }
        };
        // A branch-free pass over chunks finds a bad chunk; only that one is
        // searched cell by cell.
        const CHUNK: usize = 4096;
        let ok = |n: usize| {
            let v = self.velocity[n];
            (v[0].is_finite() & v[1].is_finite() & v[2].is_finite() & self.theta[n].is_finite())
                & (self.vapor[n] >= 0.0 && self.vapor[n] < f32::INFINITY)
                & (self.water[n] >= 0.0 && self.water[n] < f32::INFINITY)
        };
        let chunks = self.vapor.len().div_ceil(CHUNK);
        let bad_chunk = (0..chunks).into_par_iter().find_first(|&c| {
            let end = ((c + 1) * CHUNK).min(self.vapor.len());
            !(c * CHUNK..end).fold(true, |all, n| all & ok(n))
        })?;
        let end = ((bad_chunk + 1) * CHUNK).min(self.vapor.len());
        (bad_chunk * CHUNK..end).find_map(|n| why(n).map(|w| (n, w)))
    }
}

/// How often and how long one effect ran.
#[derive(Clone, Debug, Default, Serialize)]
pub struct EffectStats {
    pub effect: &'static str,
    pub runs: u64,
    pub seconds: f64,
    pub ms_per_step: f64,
    /// Sub-steps per step (diffusion coefficients above 1 with `substeps`).
    pub substeps: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct SimReport {
    pub steps: usize,
    pub dims: [usize; 3],
    pub seconds: f64,
    pub effects: Vec<EffectStats>,
    /// Ground sources (not an effect: the boundary condition).
    pub sources_seconds: f64,
    pub water_initial: f64,
    pub water_injected: f64,
    pub water_final: f64,
    pub max_cloud_water: f32,
}

pub struct Simulation {
    pub dims: [usize; 3],
    pub voxel_size: f64,
    pub origin: [f64; 3],
    pub state: State,
    /// One scratch field per type (each operator writes a new field from the
    /// old one, then swaps): 16 B/cell beside the state's 24.
    scratch_velocity: Vec<[f32; 3]>,
    scratch_scalar: Vec<f32>,
    pub profile: Profile,
    ground: Ground,
    effects: Vec<SimEffect>,
    settings: crate::scene::Simulation,
    timers: Vec<(SimEffect, u64, Duration)>,
    sources_time: Duration,
    pub step: usize,
    pub water_initial: f64,
    pub water_injected: f64,
    /// The scene's `[terrain]` under this lattice, as loaded (the glTF
    /// scene shows it without loading it again).
    pub terrain: Option<terrain::Terrain>,
}

/// The bytes the state and its scratch fields take per cell.
pub const BYTES_PER_CELL: usize = (3 + 3 + 3 + 1) * 4;

impl Simulation {
    /// A lattice at rest in the scene's atmosphere that will run `effects`
    /// (normally the plan's selection).
    pub fn new(scene: &Scene, effects: &[SimEffect]) -> Result<Simulation> {
        let l = &scene.lattice;
        let cells = crate::grid::cell_count(l.size)?;
        check_allocation(
            cells as u128 * BYTES_PER_CELL as u128,
            &format!("the simulation state of {:?}", l.size),
        )?;
        let heights = (0..l.size[2]).map(|k| l.origin[2] + l.voxel_size * k as f64);
        let profile = Profile::new(&scene.atmosphere, heights);
        let state = State::ambient(l.size, &profile);
        let water_initial = state.total_water(l.size);
        let terrain = terrain::Terrain::for_scene(scene)?;
        let heat_map = match (&terrain, &scene.terrain) {
            (Some(terrain), Some(t)) => Some(sources::HeatMap::from_terrain(
                terrain,
                l.origin[2],
                l.voxel_size,
                scene.sun.direction,
                t.elevation_gain,
            )),
            _ => None,
        };
        Ok(Simulation {
            dims: l.size,
            voxel_size: l.voxel_size,
            origin: l.origin,
            scratch_velocity: vec![[0.0; 3]; cells],
            scratch_scalar: vec![0.0; cells],
            state,
            ground: Ground::new(&scene.sources, l.size, l.voxel_size, l.seed, heat_map.as_ref()),
            profile,
            effects: SimEffect::ALL.into_iter().filter(|e| effects.contains(e)).collect(),
            settings: scene.simulation.clone(),
            timers: SimEffect::ALL.iter().map(|e| (*e, 0, Duration::ZERO)).collect(),
            sources_time: Duration::ZERO,
            step: 0,
            water_initial,
            water_injected: 0.0,
            terrain,
        })
    }

    fn substeps(k: f64) -> (usize, f32) {
        let n = k.ceil().max(1.0) as usize;
        (n, (k / n as f64) as f32)
    }

    /// One step of every selected effect; stops with the step and cell
    /// named if any cell goes non-finite or negative.
    pub fn advance(&mut self) -> Result<()> {
        let dims = self.dims;
        let t = Instant::now();
        self.water_injected += self.ground.apply(&mut self.state.theta, &mut self.state.vapor, dims);
        self.sources_time += t.elapsed();
        let s = &self.settings;
        for idx in 0..self.effects.len() {
            let effect = self.effects[idx];
            let t = Instant::now();
            let (st, sv, ss) = (&mut self.state, &mut self.scratch_velocity, &mut self.scratch_scalar);
            match effect {
                SimEffect::ViscosityPressure => {
                    velocity::viscosity_pressure(
                        &st.velocity,
                        sv,
                        dims,
                        s.viscosity as f32,
                        s.pressure as f32,
                    );
                    std::mem::swap(&mut st.velocity, sv);
                    zero_normal_velocity(&mut st.velocity, dims);
                }
                SimEffect::Buoyancy => {
                    buoyancy::buoyancy(
                        &mut st.velocity,
                        &st.theta,
                        &st.water,
                        dims,
                        &self.profile.theta,
                        s.buoyancy as f32,
                        s.water_weight as f32,
                    );
                    zero_normal_velocity(&mut st.velocity, dims);
                }
                SimEffect::Advection => {
                    let before = st.total_water(dims);
                    // Scalars first, all along the old velocity; the velocity
                    // itself last.
                    for field in [&mut st.vapor, &mut st.water, &mut st.theta] {
                        advection::advect(&st.velocity, field, ss, dims);
                        std::mem::swap(field, ss);
                    }
                    advection::advect(&st.velocity, &st.velocity, sv, dims);
                    std::mem::swap(&mut st.velocity, sv);
                    zero_normal_velocity(&mut st.velocity, dims);
                    // Only advection's own error is corrected: the water
                    // budget test checks that everything else conserves.
                    st.restore_water(before, dims);
                }
                SimEffect::VaporDiffusion | SimEffect::ThermalDiffusion => {
                    let vapor = effect == SimEffect::VaporDiffusion;
                    let (n, k) = Self::substeps(if vapor { s.vapor_diffusion } else { s.thermal_diffusion });
                    let field = if vapor { &mut st.vapor } else { &mut st.theta };
                    for _ in 0..n {
                        diffusion::diffuse(field, ss, dims, k);
                        std::mem::swap(field, ss);
                    }
                }
                SimEffect::PhaseTransition => phase::phase_transition(
                    &mut st.vapor,
                    &mut st.water,
                    &mut st.theta,
                    dims,
                    &self.profile.dry_offset,
                    self.profile.saturation,
                    s.phase_rate as f32,
                    s.latent_heat as f32,
                ),
            }
            let timer = &mut self.timers[effect as usize];
            timer.1 += 1;
            timer.2 += t.elapsed();
        }
        self.step += 1;
        if let Some((n, what)) = self.state.first_bad() {
            let g = self.density();
            let [i, j, k] = g.coords(n);
            bail!(
                "simulation stopped at step {}: {what} at cell ({i}, {j}, {k}) (world {:?})",
                self.step,
                g.world_position(i, j, k)
            );
        }
        Ok(())
    }

    /// Runs `steps` steps with a progress bar (on a terminal), calling
    /// `frame` after each step.
    pub fn run(
        &mut self,
        steps: usize,
        mut frame: impl FnMut(&Simulation) -> Result<()>,
    ) -> Result<SimReport> {
        let start = Instant::now();
        let bar = crate::progress::bar(steps as u64, "simulate");
        for _ in 0..steps {
            self.advance()?;
            frame(self)?;
            bar.inc(1);
        }
        bar.finish_and_clear();
        Ok(self.report(start.elapsed()))
    }

    fn report(&self, elapsed: Duration) -> SimReport {
        let steps = self.step.max(1) as f64;
        let effects = self
            .timers
            .iter()
            .map(|(e, runs, d)| EffectStats {
                effect: e.name(),
                runs: *runs,
                seconds: d.as_secs_f64(),
                ms_per_step: d.as_secs_f64() * 1e3 / steps,
                substeps: match e {
                    SimEffect::VaporDiffusion if *runs > 0 => Self::substeps(self.settings.vapor_diffusion).0,
                    SimEffect::ThermalDiffusion if *runs > 0 => {
                        Self::substeps(self.settings.thermal_diffusion).0
                    }
                    _ => usize::from(*runs > 0),
                },
            })
            .collect();
        SimReport {
            steps: self.step,
            dims: self.dims,
            seconds: elapsed.as_secs_f64(),
            effects,
            sources_seconds: self.sources_time.as_secs_f64(),
            water_initial: self.water_initial,
            water_injected: self.water_injected,
            water_final: self.state.total_water(self.dims),
            max_cloud_water: self.state.water.iter().cloned().fold(0.0, f32::max),
        }
    }

    fn grid<T: Copy + Default>(&self, data: Vec<T>) -> Grid<T> {
        Grid::from_vec(self.dims, self.voxel_size, self.origin, data).expect("state matches the lattice")
    }

    /// Extinction σt in 1/world-unit: `extinction · cloud water`.
    pub fn density(&self) -> ScalarGrid {
        let k = self.settings.extinction as f32;
        self.grid(self.state.water.iter().map(|w| k * w).collect())
    }
    /// Water vapour, g/kg.
    pub fn vapor(&self) -> ScalarGrid {
        self.grid(self.state.vapor.clone())
    }
    /// Air temperature in kelvin (what Blender's `temperature` grid means).
    pub fn temperature(&self) -> ScalarGrid {
        let slab = self.dims[0] * self.dims[1];
        let off = &self.profile.dry_offset;
        self.grid(self.state.theta.iter().enumerate().map(|(n, th)| th - off[n / slab] + 273.15).collect())
    }
    /// Velocity in world units per second.
    pub fn velocity(&self) -> VectorGrid {
        let k = (self.voxel_size / self.settings.step_seconds) as f32;
        self.grid(self.state.velocity.iter().map(|v| v.map(|c| c * k)).collect())
    }
}

/// Walls on every face: no flow through the lattice's boundary.
fn zero_normal_velocity(v: &mut [[f32; 3]], dims: [usize; 3]) {
    let [nx, ny, nz] = dims;
    let slab = nx * ny;
    v.par_chunks_mut(slab).enumerate().for_each(|(z, s)| {
        for y in 0..ny {
            s[nx * y][0] = 0.0;
            s[nx * y + nx - 1][0] = 0.0;
        }
        for x in 0..nx {
            s[x][1] = 0.0;
            s[x + nx * (ny - 1)][1] = 0.0;
        }
        if z == 0 || z == nz - 1 {
            s.iter_mut().for_each(|c| c[2] = 0.0);
        }
    });
}
