//! Divergence: how far a velocity grid is from incompressible. cumulus
//! writes `velocity` in world units per second (docs/conventions.md, Grid
//! names); the simulation works in cells per step. The measure reports
//! |∇·v| in lattice units (1/step: the divergence of the velocity in cells
//! per step, per cell), which needs the step's length, or in 1/s without it
//! (docs/conventions.md, Shape measures).

use serde::Serialize;

use crate::grid::VectorGrid;

/// The stencil, as the report names it.
pub const STENCIL: &str =
    "central differences (u[n+1] - u[n-1])/2 inside, one-sided u[1] - u[0] and u[n-1] - u[n-2] at the faces (wrapped round periodic sides), 0 along an axis one cell long";

/// What lies past the grid's four side faces, as the file's metadata
/// `cml_boundaries` says (docs/conventions.md, Boundaries): the stencil
/// must be the simulation's for a divergence-free field to measure zero.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Sides {
    /// Walls, or unknown: one-sided differences at the faces.
    #[default]
    Faces,
    /// x and y wrap round: central differences everywhere along them.
    Periodic,
    /// Open: the side cells are not constrained and are left out.
    Open,
}

impl Sides {
    /// From the metadata value (`walls`, `periodic`, `open`); anything else
    /// is `Faces`.
    pub fn from_metadata(value: Option<&str>) -> Sides {
        match value {
            Some("periodic") => Sides::Periodic,
            Some("open") => Sides::Open,
            _ => Sides::Faces,
        }
    }
}

/// The units a divergence is reported in.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Units {
    /// Lattice units: 1/step (the velocity in cells per step, differenced per cell).
    PerStep,
    /// 1/s, when the step's length is unknown.
    PerSecond,
}

/// Max and mean |∇·v| of a velocity grid.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Divergence {
    pub units: Units,
    pub max: f64,
    pub mean: f64,
    /// The voxel of the max, in the file's index space.
    pub max_voxel: [i64; 3],
    /// Cells measured.
    pub cells: usize,
    pub stencil: &'static str,
    pub sides: Sides,
}

/// The derivative along one axis of a line of `n` values `u(0..n)`, at `m`:
/// central inside, one-sided at both ends (first order there; exact for
/// a linear field everywhere), or wrapped round when `wrap`; 0 for a line
/// of one value.
fn derivative(n: usize, m: usize, wrap: bool, u: impl Fn(usize) -> f64) -> f64 {
    if n < 2 {
        0.0
    } else if wrap {
        0.5 * (u((m + 1) % n) - u((m + n - 1) % n))
    } else if m == 0 {
        u(1) - u(0)
    } else if m == n - 1 {
        u(n - 1) - u(n - 2)
    } else {
        0.5 * (u(m + 1) - u(m - 1))
    }
}

/// ∂v_x/∂i + ∂v_y/∂j + ∂v_z/∂k at cell (i, j, k), differenced per cell in
/// index space with the stencil [`STENCIL`], in the velocity's own units
/// per cell. For v in cells per step it is the lattice divergence in
/// 1/step; v = (x, 0, 0) in cells gives 1 everywhere, v = (x, y, −2z) 0.
pub fn divergence_at(v: &VectorGrid, i: usize, j: usize, k: usize, sides: Sides) -> f64 {
    let [nx, ny, nz] = v.dims();
    let wrap = sides == Sides::Periodic;
    derivative(nx, i, wrap, |a| v.get(a, j, k)[0] as f64)
        + derivative(ny, j, wrap, |b| v.get(i, b, k)[1] as f64)
        + derivative(nz, k, false, |c| v.get(i, j, c)[2] as f64)
}

/// Max and mean |∇·v| over every cell of `v`, each cell's value
/// [`divergence_at`] times `scale` (for a velocity in world units per
/// second: step_seconds/h gives 1/step, 1/h gives 1/s). Summed in index
/// order in f64, so the mean does not depend on threads. `index_origin` is
/// the file's index of the grid's cell (0, 0, 0). With open sides the side
/// cells are left out.
pub fn measure(v: &VectorGrid, index_origin: [i32; 3], scale: f64, units: Units, sides: Sides) -> Divergence {
    let [nx, ny, nz] = v.dims();
    let (mut max, mut sum, mut max_cell, mut cells) = (0f64, 0f64, [0; 3], 0usize);
    let side = |i: usize, n: usize| sides == Sides::Open && (i == 0 || i + 1 == n);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                if side(i, nx) || side(j, ny) {
                    continue;
                }
                cells += 1;
                let d = (divergence_at(v, i, j, k, sides) * scale).abs();
                sum += d;
                if d > max {
                    (max, max_cell) = (d, [i, j, k]);
                }
            }
        }
    }
    let max_voxel = [0, 1, 2].map(|a| index_origin[a] as i64 + max_cell[a] as i64);
    Divergence { units, max, mean: sum / cells.max(1) as f64, max_voxel, cells, stencil: STENCIL, sides }
}
