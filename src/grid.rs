//! Dense grids: the in-memory form of every volume in cumulus.
//!
//! A grid has `dims = [nx, ny, nz]` cells stored x-fastest
//! (`index = i + nx·(j + ny·k)`), a uniform voxel size `h` and an origin `o`:
//! voxel (i, j, k) is centred at `o + h·(i, j, k)` in Z-up world space, which
//! is exactly OpenVDB's linear transform (scale h, translation o;
//! docs/conventions.md, Axes and units).
//!
//! A [`NamedGrid`] is a grid with the name, class and metadata it has in a
//! file: what every reader returns and every writer takes.

use anyhow::{bail, ensure, Result};

pub mod frame;
mod named;
pub mod names;

pub use named::{GridClass, GridData, Meta, Metadata, NamedGrid, NanoValues};

/// One grid of cells of type `T` (`f32` for scalars, `[f32; 3]` for vectors).
#[derive(Clone, Debug, PartialEq)]
pub struct Grid<T> {
    dims: [usize; 3],
    voxel_size: f64,
    origin: [f64; 3],
    data: Vec<T>,
}

pub type ScalarGrid = Grid<f32>;
pub type VectorGrid = Grid<[f32; 3]>;

impl<T: Copy + Default> Grid<T> {
    /// A grid filled with `T::default()`, refused before allocating when the
    /// machine does not have the memory for it.
    pub fn new(dims: [usize; 3], voxel_size: f64, origin: [f64; 3]) -> Result<Self> {
        let cells = cell_count(dims)?;
        check_allocation(
            cells as u128 * std::mem::size_of::<T>() as u128,
            &format!("a {}x{}x{} grid", dims[0], dims[1], dims[2]),
        )?;
        Self::from_vec(dims, voxel_size, origin, vec![T::default(); cells])
    }

    pub fn from_vec(dims: [usize; 3], voxel_size: f64, origin: [f64; 3], data: Vec<T>) -> Result<Self> {
        let cells = cell_count(dims)?;
        ensure!(
            data.len() == cells,
            "grid data has {} cells but dimensions {:?} need {}",
            data.len(),
            dims,
            cells
        );
        ensure!(
            voxel_size.is_finite() && voxel_size > 0.0,
            "voxel size must be a positive finite number, got {voxel_size}"
        );
        ensure!(origin.iter().all(|o| o.is_finite()), "grid origin must be finite, got {origin:?}");
        Ok(Grid { dims, voxel_size, origin, data })
    }

    /// A grid with the same dimensions, voxel size and origin as `self`.
    pub fn like<U: Copy + Default>(&self) -> Result<Grid<U>> {
        Grid::new(self.dims, self.voxel_size, self.origin)
    }

    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }
    pub fn voxel_size(&self) -> f64 {
        self.voxel_size
    }
    pub fn origin(&self) -> [f64; 3] {
        self.origin
    }
    pub fn len(&self) -> usize {
        self.data.len()
    }
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
    pub fn data(&self) -> &[T] {
        &self.data
    }
    pub fn data_mut(&mut self) -> &mut [T] {
        &mut self.data
    }
    pub fn into_data(self) -> Vec<T> {
        self.data
    }

    #[inline]
    pub fn index(&self, i: usize, j: usize, k: usize) -> usize {
        debug_assert!(i < self.dims[0] && j < self.dims[1] && k < self.dims[2]);
        i + self.dims[0] * (j + self.dims[1] * k)
    }

    /// The (i, j, k) of a flat index.
    #[inline]
    pub fn coords(&self, index: usize) -> [usize; 3] {
        let [nx, ny, _] = self.dims;
        [index % nx, (index / nx) % ny, index / (nx * ny)]
    }

    #[inline]
    pub fn get(&self, i: usize, j: usize, k: usize) -> T {
        self.data[self.index(i, j, k)]
    }

    #[inline]
    pub fn set(&mut self, i: usize, j: usize, k: usize, value: T) {
        let n = self.index(i, j, k);
        self.data[n] = value;
    }

    /// World-space centre of voxel (i, j, k).
    pub fn world_position(&self, i: usize, j: usize, k: usize) -> [f64; 3] {
        let h = self.voxel_size;
        [self.origin[0] + h * i as f64, self.origin[1] + h * j as f64, self.origin[2] + h * k as f64]
    }
}

impl Grid<[f32; 3]> {
    /// The cells as one flat slice `[x0, y0, z0, x1, ...]`.
    pub fn flat(&self) -> &[f32] {
        self.data.as_flattened()
    }
}

/// A cell value that can be interpolated.
pub trait Cell: Copy + Default + Send + Sync {
    fn lerp(a: Self, b: Self, t: f32) -> Self;
}

impl Cell for f32 {
    #[inline]
    fn lerp(a: f32, b: f32, t: f32) -> f32 {
        a + (b - a) * t
    }
}

impl Cell for [f32; 3] {
    #[inline]
    fn lerp(a: Self, b: Self, t: f32) -> Self {
        [0, 1, 2].map(|c| a[c] + (b[c] - a[c]) * t)
    }
}

impl<T: Cell> Grid<T> {
    /// Trilinear value at a fractional index position, clamped to the grid.
    pub fn sample(&self, p: [f64; 3]) -> T {
        let mut lo = [0usize; 3];
        let mut t = [0f32; 3];
        for a in 0..3 {
            let max = (self.dims[a] - 1) as f64;
            let x = p[a].clamp(0.0, max);
            lo[a] = (x.floor() as usize).min(self.dims[a].saturating_sub(2));
            t[a] = (x - lo[a] as f64) as f32;
        }
        let hi = [0, 1, 2].map(|a| (lo[a] + 1).min(self.dims[a] - 1));
        let at = |i: usize, j: usize, k: usize| self.get(i, j, k);
        let x00 = T::lerp(at(lo[0], lo[1], lo[2]), at(hi[0], lo[1], lo[2]), t[0]);
        let x10 = T::lerp(at(lo[0], hi[1], lo[2]), at(hi[0], hi[1], lo[2]), t[0]);
        let x01 = T::lerp(at(lo[0], lo[1], hi[2]), at(hi[0], lo[1], hi[2]), t[0]);
        let x11 = T::lerp(at(lo[0], hi[1], hi[2]), at(hi[0], hi[1], hi[2]), t[0]);
        T::lerp(T::lerp(x00, x10, t[1]), T::lerp(x01, x11, t[1]), t[2])
    }

    /// The same world-space box sampled at voxel size `voxel_size`
    /// (trilinear; the first voxel centre stays where it was).
    pub fn resample(&self, voxel_size: f64) -> Result<Grid<T>> {
        ensure!(voxel_size.is_finite() && voxel_size > 0.0, "voxel size must be positive, got {voxel_size}");
        let ratio = voxel_size / self.voxel_size;
        let dims = self.dims.map(|n| (((n - 1) as f64 / ratio) + 1e-9).floor() as usize + 1);
        let mut out = Grid::<T>::new(dims, voxel_size, self.origin)?;
        let [nx, ny, _] = dims;
        use rayon::prelude::*;
        out.data.par_chunks_mut(nx * ny).enumerate().for_each(|(k, slab)| {
            for j in 0..ny {
                for i in 0..nx {
                    slab[i + nx * j] = self.sample([i as f64 * ratio, j as f64 * ratio, k as f64 * ratio]);
                }
            }
        });
        Ok(out)
    }
}

/// Number of cells of a lattice, refusing zero and overflow.
pub fn cell_count(dims: [usize; 3]) -> Result<usize> {
    if dims.contains(&0) {
        bail!("grid dimensions must all be at least 1, got {:?}", dims);
    }
    dims.iter()
        .try_fold(1usize, |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| anyhow::anyhow!("grid dimensions {:?} overflow the address space", dims))
}

/// Refuses an allocation of `bytes` that this machine cannot hold, before it
/// is attempted (an oversized `Vec` aborts the process instead of failing).
pub fn check_allocation(bytes: u128, what: &str) -> Result<()> {
    let available = available_memory_bytes();
    if bytes > available as u128 {
        bail!(
            "{what} needs {:.1} GiB but only {:.1} GiB of memory is available",
            bytes as f64 / GIB,
            available as f64 / GIB
        );
    }
    Ok(())
}

const GIB: f64 = (1u64 << 30) as f64;

/// MemAvailable from /proc/meminfo (all of u64 where that cannot be read).
pub fn available_memory_bytes() -> u64 {
    std::fs::read_to_string("/proc/meminfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("MemAvailable:"))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|kb| kb.parse::<u64>().ok())
        })
        .map(|kb| kb * 1024)
        .unwrap_or(u64::MAX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn index_is_x_fastest_and_coords_invert_it() {
        let g: ScalarGrid = Grid::new([3, 4, 5], 0.5, [1.0, 2.0, 3.0]).unwrap();
        assert_eq!(g.index(1, 0, 0), 1);
        assert_eq!(g.index(0, 1, 0), 3);
        assert_eq!(g.index(0, 0, 1), 12);
        for n in 0..g.len() {
            let [i, j, k] = g.coords(n);
            assert_eq!(g.index(i, j, k), n);
        }
        assert_eq!(g.world_position(2, 1, 4), [2.0, 2.5, 5.0]);
    }

    #[test]
    fn refuses_zero_and_oversized_lattices() {
        assert!(ScalarGrid::new([0, 4, 4], 1.0, [0.0; 3]).is_err());
        let err = ScalarGrid::new([100_000, 100_000, 100_000], 1.0, [0.0; 3]).unwrap_err();
        assert!(err.to_string().contains("GiB"), "{err}");
        assert!(ScalarGrid::new([usize::MAX, 2, 2], 1.0, [0.0; 3]).is_err());
        assert!(ScalarGrid::new([2, 2, 2], -1.0, [0.0; 3]).is_err());
    }

    #[test]
    fn resampling_reproduces_a_linear_field_exactly() {
        // Trilinear interpolation is exact for a field linear in x, y, z.
        let f = |p: [f64; 3]| (1.0 + 0.5 * p[0] - 0.25 * p[1] + 2.0 * p[2]) as f32;
        let mut g = ScalarGrid::new([9, 7, 5], 1.0, [10.0, -3.0, 2.0]).unwrap();
        for n in 0..g.len() {
            let [i, j, k] = g.coords(n);
            let v = f(g.world_position(i, j, k));
            g.data_mut()[n] = v;
        }
        for h in [0.5, 0.75, 2.0, 3.0] {
            let r = g.resample(h).unwrap();
            assert_eq!(r.origin(), g.origin());
            for n in 0..r.len() {
                let [i, j, k] = r.coords(n);
                let want = f(r.world_position(i, j, k));
                assert!(
                    (r.data()[n] - want).abs() < 1e-4,
                    "h={h} at {:?}: {} vs {want}",
                    [i, j, k],
                    r.data()[n]
                );
            }
            // The resampled box never reaches past the original one.
            for a in 0..3 {
                assert!((r.dims()[a] - 1) as f64 * h <= (g.dims()[a] - 1) as f64 + 1e-9);
            }
        }
    }
}
