//! `wind`: each layer's mean horizontal velocity nudged towards
//! `[atmosphere] wind`.

use serde::{Deserialize, Serialize};

use super::{unit, Check, Refusal};

#[derive(Clone, Debug, Deserialize, Serialize)]
#[serde(default)]
pub struct Wind {
    /// Fraction of the gap between each layer's mean horizontal velocity
    /// and `[atmosphere] wind` closed per step (0..=1, 1/steps).
    pub wind_relaxation: f64,
}

impl Wind {
    pub const KEYS: [&'static str; 1] = ["wind_relaxation"];
}

impl Default for Wind {
    fn default() -> Self {
        Wind { wind_relaxation: 0.02 }
    }
}

impl Check for Wind {
    fn check(&self) -> Result<(), Refusal> {
        unit("wind_relaxation", self.wind_relaxation)
    }
}
