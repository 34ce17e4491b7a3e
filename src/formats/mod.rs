//! Dense array files for tools without OpenVDB: NumPy `.npy` and raw
//! little-endian `f32` with a JSON or TOML sidecar.
//!
//! Each file holds one grid ([`GridData`], scalar or vector):
//!
//! - [`npy`]: written as `<f4`, C order, shape `(nx, ny, nz)` or
//!   `(nx, ny, nz, 3)`, so that `arr[i, j, k]` in NumPy is voxel (i, j, k);
//!   read from format versions 1.0–3.0, `<f4` or `<f8`, C or Fortran order.
//! - [`raw`]: the values x-fastest (`index = i + nx·(j + ny·k)`), vectors
//!   interleaved `xyzxyz`, with a [`Sidecar`] at `PATH.json` or `PATH.toml`
//!   giving dims, components, voxel size, origin and grid name.
//!
//! A `.npy` has no voxel size or origin: the caller supplies them, for
//! instance from a sidecar beside it (`cloud.npy.json`, see
//! [`Sidecar::for_npy`], [`read_sidecar`] and [`Sidecar::check_matches`]).
//! Every file is written to a temporary file that is renamed at the end
//! ([`crate::output::write_atomically`]), so a failed write leaves no broken file.

pub mod npy;
pub mod raw;

pub use npy::{read_npy, write_npy};
pub use raw::{
    read_raw, read_sidecar, sidecar_path, write_raw, write_sidecar, Dtype, Layout, Sidecar, SidecarFormat,
};

use std::io::{self, Read, Write};

use anyhow::{bail, Result};

use crate::grid::Grid;
use crate::vdb::GridData;

/// Values per I/O buffer.
const CHUNK: usize = 1 << 16;

/// Floats per cell: 1 for scalar grids, 3 for vector grids.
fn components(grid: &GridData) -> usize {
    match grid {
        GridData::Scalar(_) => 1,
        GridData::Vector(_) => 3,
    }
}

/// The cells as one x-fastest slice, vectors interleaved `[x0, y0, z0, x1, ...]`.
fn values(grid: &GridData) -> &[f32] {
    match grid {
        GridData::Scalar(g) => g.data(),
        GridData::Vector(g) => g.flat(),
    }
}

fn values_mut(grid: &mut GridData) -> &mut [f32] {
    match grid {
        GridData::Scalar(g) => g.data_mut(),
        GridData::Vector(g) => g.data_mut().as_flattened_mut(),
    }
}

/// A zero grid to read into; `Grid::new` refuses it before allocating when
/// the machine lacks the memory (`check_allocation`).
fn new_grid(dims: [usize; 3], components: usize, voxel_size: f64, origin: [f64; 3]) -> Result<GridData> {
    Ok(match components {
        1 => GridData::Scalar(Grid::new(dims, voxel_size, origin)?),
        3 => GridData::Vector(Grid::new(dims, voxel_size, origin)?),
        n => bail!("a grid has 1 or 3 components per voxel, not {n}"),
    })
}

/// Little-endian float types the readers accept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum LeFloat {
    F32,
    F64,
}

impl LeFloat {
    fn size(self) -> usize {
        match self {
            LeFloat::F32 => 4,
            LeFloat::F64 => 8,
        }
    }
}

/// Fills `out` with values of type `ty` read from `r`, narrowed to `f32`.
fn read_floats(r: &mut impl Read, ty: LeFloat, out: &mut [f32]) -> io::Result<()> {
    let size = ty.size();
    let mut bytes = vec![0u8; CHUNK.min(out.len()) * size];
    for chunk in out.chunks_mut(CHUNK) {
        let bytes = &mut bytes[..chunk.len() * size];
        r.read_exact(bytes)?;
        let raw = bytes.chunks_exact(size);
        match ty {
            LeFloat::F32 => {
                chunk.iter_mut().zip(raw).for_each(|(v, b)| *v = f32::from_le_bytes(b.try_into().unwrap()))
            }
            LeFloat::F64 => chunk
                .iter_mut()
                .zip(raw)
                .for_each(|(v, b)| *v = f64::from_le_bytes(b.try_into().unwrap()) as f32),
        }
    }
    Ok(())
}

fn write_f32le(w: &mut impl Write, values: &[f32]) -> io::Result<()> {
    let mut bytes = Vec::with_capacity(CHUNK.min(values.len()) * 4);
    for chunk in values.chunks(CHUNK) {
        bytes.clear();
        bytes.extend(chunk.iter().flat_map(|v| v.to_le_bytes()));
        w.write_all(&bytes)?;
    }
    Ok(())
}
