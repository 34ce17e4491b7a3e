//! `boundary_layer_mixing`: the eddies of a convective boundary layer the
//! lattice does not resolve, as extra diffusion below `sources.boundary_layer`.

use serde::{Deserialize, Serialize};

use super::{unit, Check, Refusal};

#[derive(Clone, Debug, Default, Deserialize, Serialize)]
#[serde(default)]
pub struct BoundaryLayerMixing {
    /// The diffusion coefficient (0..=1, per step) of vapour and heat
    /// between the cells below `sources.boundary_layer`.
    pub boundary_layer_mixing: f64,
}

impl BoundaryLayerMixing {
    pub const KEYS: [&'static str; 1] = ["boundary_layer_mixing"];
}

impl Check for BoundaryLayerMixing {
    fn check(&self) -> Result<(), Refusal> {
        unit("boundary_layer_mixing", self.boundary_layer_mixing)
    }
}
