//! `advection`: how the flow carries velocity, vapour, cloud water and heat
//! (docs/conventions.md, Advection).

use serde::{Deserialize, Serialize};

use super::{Check, Refusal};

#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(default)]
pub struct Advection {
    /// How `advection` carries the fields.
    pub advection_scheme: AdvectionScheme,
    /// How `advection` traces a cell back (either scheme).
    pub advection_trace: AdvectionTrace,
}

impl Advection {
    pub const KEYS: [&'static str; 2] = ["advection_scheme", "advection_trace"];
}

impl Check for Advection {
    /// Both are words serde has checked.
    fn check(&self) -> Result<(), Refusal> {
        Ok(())
    }
}

/// How `advection` carries the fields (docs/conventions.md, Advection).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
pub enum AdvectionScheme {
    /// Stam's one back-step with trilinear interpolation (the paper's).
    #[default]
    #[serde(rename = "semi_lagrangian")]
    SemiLagrangian,
    /// Selle et al. 2008: a forward and a backward semi-Lagrangian step
    /// estimate the error, half of it is taken back, and the result is
    /// clamped to the forward step's 8 source values.
    #[serde(rename = "maccormack")]
    MacCormack,
}

impl AdvectionScheme {
    pub fn name(self) -> &'static str {
        match self {
            AdvectionScheme::SemiLagrangian => "semi_lagrangian",
            AdvectionScheme::MacCormack => "maccormack",
        }
    }
}

/// How advection traces a cell's departure point (docs/conventions.md,
/// Advection).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AdvectionTrace {
    /// x − v(x): one step along the cell's own velocity (the paper's).
    #[default]
    Euler,
    /// x − v(x − v(x)/2): the velocity at the midpoint of that step, second
    /// order where the flow curves.
    Midpoint,
}

impl AdvectionTrace {
    pub fn name(self) -> &'static str {
        match self {
            AdvectionTrace::Euler => "euler",
            AdvectionTrace::Midpoint => "midpoint",
        }
    }
}
