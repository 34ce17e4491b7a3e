//! `pressure_projection`: the velocity made divergence-free by a multigrid
//! Poisson solve (docs/conventions.md, Pressure projection).

use serde::{Deserialize, Serialize};

use super::{refuse, Check, Refusal};

/// Iterations of the pressure projection per step (each a multigrid
/// V-cycle; a converging solve takes a few).
pub const MAX_PROJECTION_ITERATIONS: usize = 1000;

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default)]
pub struct PressureProjection {
    /// The projection stops when max |∇·v| is below this fraction of its
    /// value before the projection...
    pub projection_tolerance: f64,
    /// ...or after this many iterations.
    pub projection_iterations: usize,
}

impl PressureProjection {
    pub const KEYS: [&'static str; 2] = ["projection_tolerance", "projection_iterations"];
}

impl Default for PressureProjection {
    fn default() -> Self {
        PressureProjection { projection_tolerance: 1e-4, projection_iterations: 100 }
    }
}

impl Check for PressureProjection {
    fn check(&self) -> Result<(), Refusal> {
        if !(self.projection_tolerance >= 1e-9 && self.projection_tolerance < 1.0) {
            return refuse(
                "projection_tolerance",
                format!("must be at least 1e-9 and below 1, got {}", self.projection_tolerance),
            );
        }
        if !(1..=MAX_PROJECTION_ITERATIONS).contains(&self.projection_iterations) {
            return refuse(
                "projection_iterations",
                format!(
                    "must be between 1 and {MAX_PROJECTION_ITERATIONS}, got {}",
                    self.projection_iterations
                ),
            );
        }
        Ok(())
    }
}
