//! `phase_transition`: vapour past saturation condenses to cloud water and
//! warms the air; cloud water below it evaporates and cools it.

use serde::{Deserialize, Serialize};

use super::{unit, upto, Check, Refusal};
use crate::scene::MAX_COEFFICIENT;

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default)]
pub struct PhaseTransition {
    /// Fraction of the distance to saturation closed per step (0..=1).
    pub phase_rate: f64,
    /// Warming per g/kg of vapour condensed (K per g/kg; L/c_p ≈ 2.5).
    pub latent_heat: f64,
}

impl PhaseTransition {
    pub const KEYS: [&'static str; 2] = ["phase_rate", "latent_heat"];
}

impl Default for PhaseTransition {
    fn default() -> Self {
        PhaseTransition { phase_rate: 0.5, latent_heat: 2.5 }
    }
}

impl Check for PhaseTransition {
    fn check(&self) -> Result<(), Refusal> {
        unit("phase_rate", self.phase_rate)?;
        upto("latent_heat", self.latent_heat, MAX_COEFFICIENT)
    }
}
