//! Downdrafts: in incompressible flow the air a thermal lifts through a
//! layer comes down again beside it, so the net upward flux through a
//! horizontal layer is a small part of the gross updraft. Per layer the
//! measure is Σ w ÷ Σ max(w, 0) over every cell of the layer (the layer's
//! area cancels); 1 means no air sinks anywhere, 0 as much sinks as rises.
//! The air's density is taken as uniform (Boussinesq).

use serde::Serialize;

use crate::grid::VectorGrid;

/// The fluxes through one horizontal layer of the velocity grid.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Layer {
    /// Layer index in the file's index space, and the world height of its cell centres.
    pub layer: i64,
    pub height: f64,
    /// Σ w and Σ max(w, 0), in the velocity's units times cells.
    pub net: f64,
    pub gross: f64,
    /// net ÷ gross; None where nothing rises.
    pub ratio: Option<f64>,
}

/// The fluxes through every layer of `velocity`, lowest first (sums in
/// index order, in f64); `first_layer` is the file's index of its layer 0.
pub fn layers(velocity: &VectorGrid, first_layer: i64) -> Vec<Layer> {
    let [nx, ny, nz] = velocity.dims();
    let (h, z0) = (velocity.voxel_size(), velocity.origin()[2]);
    (0..nz)
        .map(|k| {
            let (mut net, mut gross) = (0f64, 0f64);
            for j in 0..ny {
                for i in 0..nx {
                    let w = velocity.get(i, j, k)[2] as f64;
                    net += w;
                    gross += w.max(0.0);
                }
            }
            let ratio = (gross > 0.0).then(|| net / gross);
            Layer { layer: first_layer + k as i64, height: z0 + h * k as f64, net, gross, ratio }
        })
        .collect()
}

/// The layer of `velocity` whose cell centres are nearest world height `z`;
/// None when `z` lies more than half a cell outside the grid.
pub fn layer_at(velocity: &VectorGrid, z: f64) -> Option<usize> {
    let k = ((z - velocity.origin()[2]) / velocity.voxel_size()).round();
    (k >= 0.0 && k < velocity.dims()[2] as f64).then_some(k as usize)
}
