//! `viscosity_pressure` (eq 2 of the paper): viscosity and pressure as one
//! explicit stencil on the velocity.

use serde::{Deserialize, Serialize};

use super::{unit, upto, Check, Refusal};
use crate::scene::{stability, MAX_COEFFICIENT};

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default)]
pub struct ViscosityPressure {
    /// k_v of eq 2 (0..=1).
    pub viscosity: f64,
    /// k_p of eq 2; its bound depends on k_v (von Neumann analysis,
    /// `scene/stability.rs`).
    pub pressure: f64,
}

impl ViscosityPressure {
    pub const KEYS: [&'static str; 2] = ["viscosity", "pressure"];
}

impl Default for ViscosityPressure {
    fn default() -> Self {
        ViscosityPressure { viscosity: 0.2, pressure: 0.1 }
    }
}

impl Check for ViscosityPressure {
    fn check(&self) -> Result<(), Refusal> {
        unit("viscosity", self.viscosity)?;
        upto("pressure", self.pressure, MAX_COEFFICIENT)?;
        // One amplification scan decides; the bound (a bisection of 30 scans,
        // 0.15 s unoptimised) is only worked out for the message.
        if self.pressure > 0.0 && stability::max_amplification(self.viscosity, self.pressure) > 1.0 + 1e-9 {
            let bound = stability::max_stable_pressure(self.viscosity);
            return super::refuse(
                "pressure",
                format!(
                    "{} is past the stability bound {bound:.4} for viscosity = {} (von Neumann analysis of eq 2)",
                    self.pressure, self.viscosity
                ),
            );
        }
        Ok(())
    }
}
