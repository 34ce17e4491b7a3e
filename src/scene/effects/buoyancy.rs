//! `buoyancy`: warm air rises, cloud water weighs it down.

use serde::{Deserialize, Serialize};

use super::{upto, Check, Refusal};
use crate::scene::MAX_COEFFICIENT;

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default)]
pub struct Buoyancy {
    /// Upward acceleration per kelvin of potential-temperature excess over the
    /// ambient profile (cells/step²/K).
    pub buoyancy: f64,
    /// Downward acceleration per g/kg of cloud water (its weight).
    pub water_weight: f64,
}

impl Buoyancy {
    pub const KEYS: [&'static str; 2] = ["buoyancy", "water_weight"];
}

impl Default for Buoyancy {
    fn default() -> Self {
        Buoyancy { buoyancy: 0.02, water_weight: 0.005 }
    }
}

impl Check for Buoyancy {
    fn check(&self) -> Result<(), Refusal> {
        upto("buoyancy", self.buoyancy, MAX_COEFFICIENT)?;
        upto("water_weight", self.water_weight, MAX_COEFFICIENT)
    }
}
