//! What the dense array formats ([`raw`](super::raw), [`npy`](super::npy))
//! share: a grid's values as one slice, and little-endian floats in chunks.

use std::io::{self, Read, Write};

use anyhow::{bail, Result};

use crate::grid::{Grid, GridData};

/// Values per I/O buffer.
pub(super) const CHUNK: usize = 1 << 16;

/// Floats per cell: 1 for scalar grids, 3 for vector grids.
pub(super) fn components(grid: &GridData) -> usize {
    match grid {
        GridData::Scalar(_) => 1,
        GridData::Vector(_) => 3,
    }
}

/// The cells as one x-fastest slice, vectors interleaved `[x0, y0, z0, x1, ...]`.
pub(super) fn values(grid: &GridData) -> &[f32] {
    match grid {
        GridData::Scalar(g) => g.data(),
        GridData::Vector(g) => g.flat(),
    }
}

pub(super) fn values_mut(grid: &mut GridData) -> &mut [f32] {
    match grid {
        GridData::Scalar(g) => g.data_mut(),
        GridData::Vector(g) => g.data_mut().as_flattened_mut(),
    }
}

/// A zero grid to read into; `Grid::new` refuses it before allocating when
/// the machine lacks the memory (`check_allocation`).
pub(super) fn new_grid(
    dims: [usize; 3],
    components: usize,
    voxel_size: f64,
    origin: [f64; 3],
) -> Result<GridData> {
    Ok(match components {
        1 => GridData::Scalar(Grid::new(dims, voxel_size, origin)?),
        3 => GridData::Vector(Grid::new(dims, voxel_size, origin)?),
        n => bail!("a grid has 1 or 3 components per voxel, not {n}"),
    })
}

/// Little-endian float types the readers accept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum LeFloat {
    F32,
    F64,
}

impl LeFloat {
    pub(super) fn size(self) -> usize {
        match self {
            LeFloat::F32 => 4,
            LeFloat::F64 => 8,
        }
    }
}

/// Fills `out` with values of type `ty` read from `r`, narrowed to `f32`.
pub(super) fn read_floats(r: &mut impl Read, ty: LeFloat, out: &mut [f32]) -> io::Result<()> {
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

pub(super) fn write_f32le(w: &mut impl Write, values: &[f32]) -> io::Result<()> {
    let mut bytes = Vec::with_capacity(CHUNK.min(values.len()) * 4);
    for chunk in values.chunks(CHUNK) {
        bytes.clear();
        bytes.extend(chunk.iter().flat_map(|v| v.to_le_bytes()));
        w.write_all(&bytes)?;
    }
    Ok(())
}
