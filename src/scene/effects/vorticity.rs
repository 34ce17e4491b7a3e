//! `vorticity_confinement`: a force that feeds back the small vortices the
//! lattice's numerical diffusion damps (docs/conventions.md, Vorticity
//! confinement).

use serde::{Deserialize, Serialize};

use super::{refuse, Check, Refusal};

/// Vorticity confinement's ε (`simulation.vorticity`): past it the force
/// feeds the vortices it sharpens faster than viscosity and advection damp
/// them and a run grows without bound (measured; docs/conventions.md,
/// Vorticity confinement).
pub const MAX_VORTICITY: f64 = 1.0;

#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(default)]
pub struct VorticityConfinement {
    /// ε of vorticity confinement (0..=MAX_VORTICITY).
    pub vorticity: f64,
}

impl VorticityConfinement {
    pub const KEYS: [&'static str; 1] = ["vorticity"];
}

impl Check for VorticityConfinement {
    fn check(&self) -> Result<(), Refusal> {
        if !(self.vorticity.is_finite() && (0.0..=MAX_VORTICITY).contains(&self.vorticity)) {
            return refuse(
                "vorticity",
                format!(
                    "must be between 0 and the stability bound {MAX_VORTICITY} of vorticity confinement, got {}",
                    self.vorticity
                ),
            );
        }
        Ok(())
    }
}
