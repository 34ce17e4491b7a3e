//! `vapor_diffusion` and `thermal_diffusion` (eqs 4 and 5): explicit
//! diffusion of vapour and of heat, split into sub-steps past the bound.

use serde::{Deserialize, Serialize};

use super::{refuse, upto, Check, Refusal};

/// Diffusion sub-steps per step with `simulation.substeps`.
pub const MAX_SUBSTEPS: usize = 100;

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default)]
pub struct Diffusion {
    /// k_wv of eq 4 (0..=1, or more with `substeps`).
    pub vapor_diffusion: f64,
    /// k_E of eq 5 (0..=1, or more with `substeps`).
    pub thermal_diffusion: f64,
    /// Split a diffusion coefficient above 1 into stable sub-steps instead of refusing it.
    pub substeps: bool,
}

impl Diffusion {
    pub const KEYS: [&'static str; 3] = ["vapor_diffusion", "thermal_diffusion", "substeps"];
}

impl Default for Diffusion {
    fn default() -> Self {
        Diffusion { vapor_diffusion: 0.05, thermal_diffusion: 0.05, substeps: false }
    }
}

impl Check for Diffusion {
    fn check(&self) -> Result<(), Refusal> {
        for (key, v) in
            [("vapor_diffusion", self.vapor_diffusion), ("thermal_diffusion", self.thermal_diffusion)]
        {
            if self.substeps {
                // One sub-step per unit of the coefficient: this bounds the time.
                upto(key, v, MAX_SUBSTEPS as f64)?;
            } else if !(0.0..=1.0).contains(&v) {
                return refuse(key, format!("{v} is past the stability bound 1 of explicit diffusion (set simulation.substeps = true to split it into stable sub-steps)"));
            }
        }
        Ok(())
    }
}
