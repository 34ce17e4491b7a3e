//! The registry of CML effects: everything the rest of the program knows
//! about an effect, one entry per effect, in the order a step runs them.
//!
//! The plan reads an entry's variables to decide which effects an output
//! needs; the simulation calls its step and times it in the entry's slot
//! (its index in [`REGISTRY`]); the run report lists the effects in this
//! order; `cumulus run` writes every entry's coefficients into the `.vdb`
//! metadata under their keys.
//!
//! A new effect is its operator file (the operator and a
//! `step(&mut Fields)`), its settings file in `scene/effects/` (keys,
//! defaults, bounds) and one entry here, with its word in
//! `scene::SimEffect` (README, "Adding an effect"). The order (and so
//! [`SimEffect::ALL`]) is this list's, not the enum's.

use super::diffusion::substeps;
use super::state::Fields;
use super::{advection, buoyancy, diffusion, phase, projection, velocity, vorticity, wind};
use crate::grid::names;
use crate::scene::{AdvectionScheme, SimEffect, SimulationSettings as Settings};

/// A variable of the lattice's state, for the plan's dependency analysis.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Var {
    Velocity,
    Vapor,
    CloudWater,
    Energy,
}

impl Var {
    pub fn name(self) -> &'static str {
        match self {
            Var::Velocity => names::VELOCITY,
            Var::Vapor => names::VAPOR,
            Var::CloudWater => "cloud water",
            Var::Energy => names::TEMPERATURE,
        }
    }
}

/// A coefficient of `[simulation]` and the metadata key it is written under.
pub struct Coefficient {
    /// Its key in `[simulation]`.
    pub field: &'static str,
    /// Its `.vdb` metadata key: `cml_` and the field.
    pub metadata: &'static str,
    pub value: fn(&Settings) -> f64,
}

/// One CML effect (section 4 of the paper).
pub struct Effect {
    pub id: SimEffect,
    /// Its name in `simulation.effects`, the plan and the report.
    pub name: &'static str,
    pub reads: &'static [Var],
    pub writes: &'static [Var],
    /// Sets air at rest in motion. Without a running effect that does, the
    /// velocity stays zero and the plan skips the effects that `need_motion`.
    pub starts_motion: bool,
    /// Changes nothing while the velocity is zero.
    pub needs_motion: bool,
    /// Its coefficients, in the order the metadata lists them.
    pub coefficients: &'static [Coefficient],
    pub step: fn(&mut Fields),
    /// Passes of the operator one step makes (reported).
    pub substeps: fn(&Settings) -> usize,
    /// The most bytes per lattice cell its work space takes (`Fields::workspace`;
    /// the plan's memory estimate).
    pub bytes_per_cell: fn(&Settings) -> usize,
}

const fn one(_: &Settings) -> usize {
    1
}

const fn none(_: &Settings) -> usize {
    0
}

/// Every effect, in run order.
pub const REGISTRY: &[Effect] = {
    use Var::*;
    &[
        Effect {
            id: SimEffect::ViscosityPressure,
            name: "viscosity_pressure",
            reads: &[Velocity],
            writes: &[Velocity],
            starts_motion: false,
            needs_motion: true,
            coefficients: &[
                Coefficient {
                    field: "viscosity",
                    metadata: "cml_viscosity",
                    value: |s| s.effect.viscosity_pressure.viscosity,
                },
                Coefficient {
                    field: "pressure",
                    metadata: "cml_pressure",
                    value: |s| s.effect.viscosity_pressure.pressure,
                },
            ],
            step: velocity::step,
            substeps: one,
            bytes_per_cell: none,
        },
        Effect {
            id: SimEffect::Advection,
            name: "advection",
            reads: &[Velocity, Vapor, CloudWater, Energy],
            writes: &[Velocity, Vapor, CloudWater, Energy],
            starts_motion: false,
            needs_motion: true,
            coefficients: &[],
            step: advection::step,
            substeps: one,
            bytes_per_cell: |s| match s.effect.advection.advection_scheme {
                AdvectionScheme::MacCormack => advection::MACCORMACK_BYTES_PER_CELL,
                AdvectionScheme::SemiLagrangian => 0,
            },
        },
        Effect {
            id: SimEffect::VaporDiffusion,
            name: "vapor_diffusion",
            reads: &[Vapor],
            writes: &[Vapor],
            starts_motion: false,
            needs_motion: false,
            coefficients: &[Coefficient {
                field: "vapor_diffusion",
                metadata: "cml_vapor_diffusion",
                value: |s| s.effect.diffusion.vapor_diffusion,
            }],
            step: diffusion::vapor_step,
            substeps: |s| substeps(s.effect.diffusion.vapor_diffusion).0,
            bytes_per_cell: none,
        },
        Effect {
            id: SimEffect::ThermalDiffusion,
            name: "thermal_diffusion",
            reads: &[Energy],
            writes: &[Energy],
            starts_motion: false,
            needs_motion: false,
            coefficients: &[Coefficient {
                field: "thermal_diffusion",
                metadata: "cml_thermal_diffusion",
                value: |s| s.effect.diffusion.thermal_diffusion,
            }],
            step: diffusion::thermal_step,
            substeps: |s| substeps(s.effect.diffusion.thermal_diffusion).0,
            bytes_per_cell: none,
        },
        Effect {
            id: SimEffect::BoundaryLayerMixing,
            name: "boundary_layer_mixing",
            reads: &[Vapor, Energy],
            writes: &[Vapor, Energy],
            starts_motion: false,
            needs_motion: false,
            coefficients: &[Coefficient {
                field: "boundary_layer_mixing",
                metadata: "cml_boundary_layer_mixing",
                value: |s| s.effect.boundary_layer_mixing.boundary_layer_mixing,
            }],
            step: diffusion::boundary_layer_step,
            substeps: one,
            bytes_per_cell: none,
        },
        Effect {
            id: SimEffect::Buoyancy,
            name: "buoyancy",
            reads: &[Energy, CloudWater],
            writes: &[Velocity],
            starts_motion: true,
            needs_motion: false,
            coefficients: &[
                Coefficient {
                    field: "buoyancy",
                    metadata: "cml_buoyancy",
                    value: |s| s.effect.buoyancy.buoyancy,
                },
                Coefficient {
                    field: "water_weight",
                    metadata: "cml_water_weight",
                    value: |s| s.effect.buoyancy.water_weight,
                },
            ],
            step: buoyancy::step,
            substeps: one,
            bytes_per_cell: none,
        },
        Effect {
            id: SimEffect::Wind,
            name: "wind",
            reads: &[Velocity],
            writes: &[Velocity],
            // The lattice starts with the profile's wind (Simulation::new).
            starts_motion: true,
            needs_motion: false,
            coefficients: &[Coefficient {
                field: "wind_relaxation",
                metadata: "cml_wind_relaxation",
                value: |s| s.effect.wind.wind_relaxation,
            }],
            step: wind::step,
            substeps: one,
            bytes_per_cell: none,
        },
        Effect {
            id: SimEffect::PhaseTransition,
            name: "phase_transition",
            reads: &[Vapor, CloudWater, Energy],
            writes: &[Vapor, CloudWater, Energy],
            starts_motion: false,
            needs_motion: false,
            coefficients: &[
                Coefficient {
                    field: "phase_rate",
                    metadata: "cml_phase_rate",
                    value: |s| s.effect.phase_transition.phase_rate,
                },
                Coefficient {
                    field: "latent_heat",
                    metadata: "cml_latent_heat",
                    value: |s| s.effect.phase_transition.latent_heat,
                },
            ],
            step: phase::step,
            substeps: one,
            bytes_per_cell: none,
        },
        Effect {
            id: SimEffect::VorticityConfinement,
            name: "vorticity_confinement",
            reads: &[Velocity],
            writes: &[Velocity],
            starts_motion: false,
            needs_motion: true,
            coefficients: &[Coefficient {
                field: "vorticity",
                metadata: "cml_vorticity",
                value: |s| s.effect.vorticity_confinement.vorticity,
            }],
            step: vorticity::step,
            substeps: one,
            bytes_per_cell: none,
        },
        // Last: the stored and exported velocity, and the next step's
        // advection, see a divergence-free field.
        Effect {
            id: SimEffect::PressureProjection,
            name: "pressure_projection",
            reads: &[Velocity],
            writes: &[Velocity],
            starts_motion: false,
            needs_motion: true,
            coefficients: &[Coefficient {
                field: "projection_tolerance",
                metadata: "cml_projection_tolerance",
                value: |s| s.effect.pressure_projection.projection_tolerance,
            }],
            step: projection::step,
            substeps: one,
            bytes_per_cell: |_| projection::MAX_BYTES_PER_CELL,
        },
    ]
};

/// Not an effect's coefficient: how cloud water becomes the density grid
/// (`Simulation::density`), written beside the effects' coefficients.
pub static EXTINCTION: Coefficient =
    Coefficient { field: "extinction", metadata: "cml_extinction", value: |s| s.extinction };

/// Every coefficient the `.vdb` metadata records: the effects' in run order,
/// then [`EXTINCTION`].
pub fn coefficients() -> impl Iterator<Item = &'static Coefficient> {
    REGISTRY.iter().flat_map(|e| e.coefficients).chain(std::iter::once(&EXTINCTION))
}

/// The registry's entry of an effect.
pub fn of(effect: SimEffect) -> &'static Effect {
    REGISTRY
        .iter()
        .find(|e| e.id == effect)
        .expect("every SimEffect is registered (test every_effect_is_registered)")
}

impl SimEffect {
    /// Every effect, in run order.
    pub const ALL: [SimEffect; REGISTRY.len()] = {
        let mut all = [SimEffect::Advection; REGISTRY.len()];
        let mut n = 0;
        while n < all.len() {
            all[n] = REGISTRY[n].id;
            n += 1;
        }
        all
    };

    pub fn name(self) -> &'static str {
        of(self).name
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The run order. Changing it changes every simulated cloud: do it on
    /// purpose, with this list.
    #[test]
    fn the_run_order_is_pinned() {
        let names: Vec<_> = REGISTRY.iter().map(|e| e.name).collect();
        assert_eq!(
            names,
            [
                "viscosity_pressure",
                "advection",
                "vapor_diffusion",
                "thermal_diffusion",
                "boundary_layer_mixing",
                "buoyancy",
                "wind",
                "phase_transition",
                "vorticity_confinement",
                "pressure_projection"
            ]
        );
        assert_eq!(SimEffect::ALL.map(SimEffect::name), names[..]);
    }

    /// Every word a scene may use has one entry, under the same name.
    #[test]
    fn every_effect_is_registered() {
        let words = crate::scene::words::<SimEffect>();
        assert_eq!(words.len(), REGISTRY.len());
        for (v, e) in words {
            let entries: Vec<_> = REGISTRY.iter().filter(|r| r.id == e).collect();
            assert_eq!(entries.len(), 1, "{v} has one entry");
            assert_eq!(entries[0].name, v, "the registry's name is the scene's");
        }
    }

    /// A coefficient's field is a key of `[simulation]` (which refuses
    /// unknown and repeated keys) holding the value it reads, and its
    /// metadata key is `cml_` and that key.
    #[test]
    fn coefficients_name_their_scene_keys() {
        // Distinct values, so that a coefficient reading another field shows.
        let value = |n: usize| 0.125 * (n + 1) as f64;
        let text: String =
            coefficients().enumerate().map(|(n, c)| format!("{} = {}\n", c.field, value(n))).collect();
        let s: Settings = toml::from_str(&text).unwrap();
        for (n, c) in coefficients().enumerate() {
            assert_eq!(c.metadata, format!("cml_{}", c.field));
            assert_eq!((c.value)(&s), value(n), "{} reads its own field", c.field);
        }
    }

    /// The metadata keys `cumulus run` has always written, in this order.
    #[test]
    fn the_metadata_keys_are_pinned() {
        let keys: Vec<_> = coefficients().map(|c| c.metadata).collect();
        assert_eq!(
            keys,
            [
                "cml_viscosity",
                "cml_pressure",
                "cml_vapor_diffusion",
                "cml_thermal_diffusion",
                "cml_boundary_layer_mixing",
                "cml_buoyancy",
                "cml_water_weight",
                "cml_wind_relaxation",
                "cml_phase_rate",
                "cml_latent_heat",
                "cml_vorticity",
                "cml_projection_tolerance",
                "cml_extinction"
            ]
        );
    }
}
