//! The simulate stage: clouds grown on a Coupled Map Lattice (section 4).
//!
//! Each cell holds velocity (cells per step), water vapour and cloud water
//! (g/kg) and potential temperature (°C; see [`atmosphere`]). One step runs
//! the ground sources and then each effect the plan selected, in the order of
//! the [`effects`] registry (pinned by a test there; `cumulus plan` lists
//! it). An effect that is not selected is not called at all; its counter
//! and timer stay at zero.
//!
//! Each effect is one operator file holding the operator and its step
//! ([`state::Fields`] in, the state updated; its own memory in its
//! work-space slot, [`state::workspace`]); [`effects`] registers them; its
//! settings are its file in `scene/effects/` (README, "Adding an effect").
//!
//! Boundaries: heat and vapour enter through the bottom layer; the ground
//! and the top are walls with zero normal velocity and zero flux of heat
//! and water (diffusion's neighbours outside the lattice are the cell
//! itself; advection's back-trace is clamped inside), and so are the sides
//! unless `simulation.boundaries` makes them periodic (everything wraps) or
//! open ([`state::Edge`]; docs/conventions.md, Boundaries).
//!
//! Every operator writes each cell from its inputs alone, slabs in parallel,
//! with sums in a fixed order: results are bit-identical for any number of
//! threads.

pub mod advection;
pub mod atmosphere;
pub mod buoyancy;
pub mod diffusion;
pub mod effects;
pub mod phase;
pub mod poisson;
pub mod projection;
pub mod sources;
pub mod spectral;
pub mod state;
pub mod terrain;
pub mod velocity;
pub mod vorticity;
pub mod wind;

use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use serde::Serialize;

use crate::grid::{check_allocation, Grid, ScalarGrid, VectorGrid};
use crate::scene::{Scene, SimEffect};
use atmosphere::Profile;
use effects::REGISTRY;
use sources::GroundSources;
use state::Edge;
pub use state::State;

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
    /// The pressure projection's residual, iterations and divergence, when
    /// it ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub projection: Option<projection::Report>,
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
    /// Each registered effect's own work space, by slot (None until it
    /// first runs).
    workspaces: Vec<Option<state::Workspace>>,
    pub profile: Profile,
    ground: GroundSources,
    /// The selected effects' slots in the registry, in run order.
    selected: Vec<usize>,
    settings: crate::scene::SimulationSettings,
    /// Runs and time of every registered effect, by slot.
    timers: Vec<(u64, Duration)>,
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

/// The bytes per cell a simulation running `effects` allocates:
/// [`BYTES_PER_CELL`] and each effect's work space.
pub fn bytes_per_cell(settings: &crate::scene::SimulationSettings, effects: &[SimEffect]) -> usize {
    BYTES_PER_CELL
        + REGISTRY
            .iter()
            .filter(|e| effects.contains(&e.id))
            .map(|e| (e.bytes_per_cell)(settings))
            .sum::<usize>()
}

impl Simulation {
    /// A lattice at rest in the scene's atmosphere that will run `effects`
    /// (normally the plan's selection).
    pub fn new(scene: &Scene, effects: &[SimEffect]) -> Result<Simulation> {
        let l = &scene.lattice;
        let cells = crate::grid::cell_count(l.size)?;
        check_allocation(
            cells as u128 * bytes_per_cell(&scene.simulation, effects) as u128,
            &format!("the simulation state of {:?}", l.size),
        )?;
        let heights = (0..l.size[2]).map(|k| l.origin[2] + l.voxel_size * k as f64);
        let mut profile = Profile::new(&scene.atmosphere, heights).with_wind(
            &scene.atmosphere.wind,
            l.origin[2],
            l.voxel_size,
            scene.simulation.step_seconds,
        );
        profile.boundary_layers = (0..l.size[2])
            .take_while(|&k| l.origin[2] + l.voxel_size * (k as f64) < scene.sources.boundary_layer)
            .count();
        let mut state = State::ambient(l.size, &profile);
        // The turbulent ground's start: a perturbed boundary layer and the
        // wind already blowing (each nothing unless the scene asks for it).
        sources::perturb_boundary_layer(
            &mut state.theta,
            l.size,
            l.origin[2],
            l.voxel_size,
            &scene.sources,
            l.seed,
        );
        if effects.contains(&SimEffect::Wind) {
            wind::start(&mut state.velocity, Edge::of(l.size, scene.simulation.boundaries), &profile.wind);
        }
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
            workspaces: (0..REGISTRY.len()).map(|_| None).collect(),
            state,
            ground: GroundSources::new(
                &scene.sources,
                l.size,
                l.voxel_size,
                scene.simulation.step_seconds,
                l.seed,
                heat_map.as_ref(),
            ),
            profile,
            selected: (0..REGISTRY.len()).filter(|&n| effects.contains(&REGISTRY[n].id)).collect(),
            settings: scene.simulation.clone(),
            timers: vec![(0, Duration::ZERO); REGISTRY.len()],
            sources_time: Duration::ZERO,
            step: 0,
            water_initial,
            water_injected: 0.0,
            terrain,
        })
    }

    /// One step of every selected effect; stops with the step and cell
    /// named if any cell goes non-finite or negative.
    pub fn advance(&mut self) -> Result<()> {
        let dims = self.dims;
        let t = Instant::now();
        self.water_injected += self.ground.apply(&mut self.state.theta, &mut self.state.vapor, dims);
        self.sources_time += t.elapsed();
        for &slot in &self.selected {
            let t = Instant::now();
            (REGISTRY[slot].step)(&mut state::Fields {
                state: &mut self.state,
                scratch_velocity: &mut self.scratch_velocity,
                scratch_scalar: &mut self.scratch_scalar,
                dims,
                profile: &self.profile,
                settings: &self.settings,
                workspace: &mut self.workspaces[slot],
            });
            let timer = &mut self.timers[slot];
            timer.0 += 1;
            timer.1 += t.elapsed();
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
        let effects = REGISTRY
            .iter()
            .zip(&self.timers)
            .map(|(e, (runs, d))| EffectStats {
                effect: e.name,
                runs: *runs,
                seconds: d.as_secs_f64(),
                ms_per_step: d.as_secs_f64() * 1e3 / steps,
                substeps: if *runs > 0 { (e.substeps)(&self.settings) } else { 0 },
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
            projection: REGISTRY
                .iter()
                .position(|e| e.id == SimEffect::PressureProjection)
                .and_then(|slot| self.workspaces[slot].as_ref()?.downcast_ref::<projection::Projection>())
                .and_then(|p| p.report(&self.settings)),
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
