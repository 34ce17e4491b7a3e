//! The settings of the simulation's effects, one file per operator: the
//! keys it reads from `[simulation]`, their defaults, their bounds and
//! their meaning. `[simulation]` holds them all in one flat table
//! (`SimulationSettings` flattens each struct), so a scene names a key the
//! same whichever effect owns it.
//!
//! These files import nothing of the stages: the scene composes them and
//! the simulation's operators read them (`simulate/effects.rs` is the
//! registry that ties an effect's name, settings and step together).
//! Adding an effect's settings is a file here and one line in [`Effects`].

mod advection;
mod boundary_layer;
mod buoyancy;
mod diffusion;
mod phase;
mod projection;
mod velocity;
mod vorticity;
mod wind;

pub use advection::{Advection, AdvectionScheme, AdvectionTrace};
pub use boundary_layer::BoundaryLayerMixing;
pub use buoyancy::Buoyancy;
pub use diffusion::{Diffusion, MAX_SUBSTEPS};
pub use phase::PhaseTransition;
pub use projection::{PressureProjection, MAX_PROJECTION_ITERATIONS};
pub use velocity::ViscosityPressure;
pub use vorticity::{VorticityConfinement, MAX_VORTICITY};
pub use wind::Wind;

/// A failed check: the dotted key and what is wrong with its value.
pub type Refusal = (String, String);

/// What an effect's settings check about themselves.
pub trait Check {
    /// Every key's value within its bounds; the error names the key
    /// (`simulation.KEY`).
    fn check(&self) -> Result<(), Refusal>;
}

/// Declares [`Effects`], the settings of every effect side by side, and
/// checks them all in the order listed.
macro_rules! effects {
    ($($(#[$doc:meta])* $field:ident: $ty:ty,)*) => {
        /// The settings of every effect (each flattened into `[simulation]`).
        #[derive(Clone, Debug, Default, serde::Deserialize, serde::Serialize)]
        pub struct Effects {
            $($(#[$doc])* #[serde(flatten)] pub $field: $ty,)*
        }

        impl Check for Effects {
            fn check(&self) -> Result<(), Refusal> {
                $(self.$field.check()?;)*
                Ok(())
            }
        }

        impl Effects {
            /// Every key the effects' settings read from `[simulation]`.
            pub fn keys() -> Vec<&'static str> {
                let mut keys = Vec::new();
                $(keys.extend(<$ty>::KEYS);)*
                keys
            }
        }
    };
}

effects! {
    viscosity_pressure: ViscosityPressure,
    advection: Advection,
    diffusion: Diffusion,
    boundary_layer_mixing: BoundaryLayerMixing,
    buoyancy: Buoyancy,
    wind: Wind,
    phase_transition: PhaseTransition,
    vorticity_confinement: VorticityConfinement,
    pressure_projection: PressureProjection,
}

fn refuse(key: &str, msg: String) -> Result<(), Refusal> {
    Err((format!("simulation.{key}"), msg))
}

/// `v` within 0..=1.
fn unit(key: &str, v: f64) -> Result<(), Refusal> {
    if (0.0..=1.0).contains(&v) {
        Ok(())
    } else {
        refuse(key, format!("must be between 0 and 1, got {v}"))
    }
}

/// `v` a non-negative number at most `max`.
fn upto(key: &str, v: f64, max: f64) -> Result<(), Refusal> {
    if v.is_finite() && v >= 0.0 && v <= max {
        Ok(())
    } else {
        refuse(key, format!("must be a number between 0 and {max:e}, got {v}"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Each struct's `KEYS` are its fields: a key missing there would be
    /// refused as unknown, one too many accepted and ignored.
    #[test]
    fn the_keys_are_the_fields() {
        let table = toml::Table::try_from(Effects::default()).unwrap();
        let mut fields: Vec<&str> = table.keys().map(String::as_str).collect();
        let mut keys = Effects::keys();
        fields.sort();
        keys.sort();
        assert_eq!(fields, keys);
    }

    /// Every effect's defaults are within its bounds.
    #[test]
    fn the_defaults_pass_their_checks() {
        Effects::default().check().unwrap();
    }
}

#[cfg(test)]
mod errors {
    use crate::scene::{Scene, DEFAULT_SCENE};

    fn refusal(from: &str, to: &str) -> String {
        assert!(DEFAULT_SCENE.contains(from), "{from}");
        let text = DEFAULT_SCENE.replacen(from, to, 1);
        Scene::from_toml(&text, ".".into()).unwrap_err().to_string()
    }

    /// serde reads the flattened keys without their places; the error still
    /// names the key and its line, whichever effect owns it.
    #[test]
    fn a_bad_effect_key_is_named_with_its_line() {
        let line = |key: &str| {
            let n = DEFAULT_SCENE.lines().position(|l| l.starts_with(&format!("{key} ="))).unwrap();
            format!("line {}, key simulation.{key}: ", n + 1)
        };
        for (from, to, key, why) in [
            ("viscosity = 0.1", "viscosity = \"x\"", "viscosity", "invalid type: string \"x\", expected f64"),
            (
                "advection_scheme = \"maccormack\"",
                "advection_scheme = \"nope\"",
                "advection_scheme",
                "unknown variant `nope`",
            ),
            ("viscosity = 0.1", "viscosity = 1.5", "viscosity", "must be between 0 and 1, got 1.5"),
            (
                "projection_iterations = ",
                "projection_iterations = -3 #",
                "projection_iterations",
                "invalid value",
            ),
        ] {
            let msg = refusal(from, to);
            assert!(msg.starts_with(&line(key)) && msg.contains(why), "{to}: {msg}");
        }
        let msg = refusal("viscosity = 0.1", "visocsity = 0.1");
        assert!(msg.starts_with(&line("viscosity").replace("viscosity", "visocsity")), "{msg}");
        assert!(
            msg.contains("unknown field `visocsity`, expected one of steps,") && msg.contains("vorticity"),
            "{msg}"
        );
    }
}
