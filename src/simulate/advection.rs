//! Semi-Lagrangian advection (Stam 1999): each cell takes the value found by
//! tracing its velocity one step back, interpolated trilinearly. The
//! back-trace is clamped to the lattice and the interpolated value to the
//! range of the 8 cells it came from, so advection is unconditionally stable
//! and creates no new extrema (no negative water).
//!
//! Velocity is in cells per step. Velocity itself and the three scalar
//! fields are carried in one pass (one back-trace per cell).

use rayon::prelude::*;

/// Carries `velocity` and the `scalars` along `velocity`, writing into the
/// `*_out` buffers.
pub fn advect(
    velocity: &[[f32; 3]],
    scalars: [&[f32]; 3],
    velocity_out: &mut [[f32; 3]],
    scalars_out: [&mut [f32]; 3],
    dims: [usize; 3],
) {
    let [nx, ny, _] = dims;
    let slab = nx * ny;
    let [o0, o1, o2] = scalars_out;
    velocity_out
        .par_chunks_mut(slab)
        .zip(o0.par_chunks_mut(slab))
        .zip(o1.par_chunks_mut(slab))
        .zip(o2.par_chunks_mut(slab))
        .enumerate()
        .for_each(|(z, (((vo, a), b), c))| {
            for y in 0..ny {
                for x in 0..nx {
                    let n = x + nx * y;
                    let v = velocity[n + slab * z];
                    let p = [x as f32 - v[0], y as f32 - v[1], z as f32 - v[2]];
                    let s = Stencil::new(p, dims);
                    // Gather each corner's six values once, then interpolate
                    // all six lanes together.
                    let corners = s.index.map(|i| {
                        let v = velocity[i];
                        [v[0], v[1], v[2], scalars[0][i], scalars[1][i], scalars[2][i], 0.0, 0.0]
                    });
                    let out = s.interpolate(&corners);
                    vo[n] = [out[0], out[1], out[2]];
                    a[n] = out[3];
                    b[n] = out[4];
                    c[n] = out[5];
                }
            }
        });
}

/// The 8 cells and weights of a trilinear lookup at a clamped position.
pub struct Stencil {
    pub index: [usize; 8],
    t: [f32; 3],
}

impl Stencil {
    pub fn new(p: [f32; 3], dims: [usize; 3]) -> Stencil {
        let mut lo = [0usize; 3];
        let mut hi = [0usize; 3];
        let mut t = [0f32; 3];
        for a in 0..3 {
            let max = (dims[a] - 1) as f32;
            let q = if p[a].is_finite() { p[a].clamp(0.0, max) } else { 0.0 };
            // q ≥ 0, so truncation is floor (and, unlike floorf, no libm call).
            lo[a] = q as usize;
            hi[a] = (lo[a] + 1).min(dims[a] - 1);
            t[a] = q - lo[a] as f32;
        }
        let [nx, ny, _] = dims;
        let idx = |x: usize, y: usize, z: usize| x + nx * (y + ny * z);
        Stencil {
            index: [
                idx(lo[0], lo[1], lo[2]),
                idx(hi[0], lo[1], lo[2]),
                idx(lo[0], hi[1], lo[2]),
                idx(hi[0], hi[1], lo[2]),
                idx(lo[0], lo[1], hi[2]),
                idx(hi[0], lo[1], hi[2]),
                idx(lo[0], hi[1], hi[2]),
                idx(hi[0], hi[1], hi[2]),
            ],
            t,
        }
    }

    /// Trilinear interpolation of 8 lanes at once, each clamped to its
    /// corners' range (no new extrema: no negative water).
    #[inline]
    pub fn interpolate(&self, c: &[[f32; 8]; 8]) -> [f32; 8] {
        let [tx, ty, tz] = self.t;
        let lerp = |a: &[f32; 8], b: &[f32; 8], t: f32| -> [f32; 8] {
            std::array::from_fn(|l| a[l] + (b[l] - a[l]) * t)
        };
        let x00 = lerp(&c[0], &c[1], tx);
        let x10 = lerp(&c[2], &c[3], tx);
        let x01 = lerp(&c[4], &c[5], tx);
        let x11 = lerp(&c[6], &c[7], tx);
        let v = lerp(&lerp(&x00, &x10, ty), &lerp(&x01, &x11, ty), tz);
        let (mut lo, mut hi) = ([f32::INFINITY; 8], [f32::NEG_INFINITY; 8]);
        for corner in c {
            for l in 0..8 {
                lo[l] = lo[l].min(corner[l]);
                hi[l] = hi[l].max(corner[l]);
            }
        }
        std::array::from_fn(|l| if lo[l] <= hi[l] { v[l].clamp(lo[l], hi[l]) } else { v[l] })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(vel: &[[f32; 3]], field: &[f32], dims: [usize; 3]) -> Vec<f32> {
        let n = field.len();
        let mut vo = vec![[0.0; 3]; n];
        let (mut a, mut b, mut c) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        advect(vel, [field, field, field], &mut vo, [&mut a, &mut b, &mut c], dims);
        assert_eq!(a, b);
        a
    }

    #[test]
    fn a_constant_field_stays_constant() {
        let dims = [7, 5, 6];
        let n = 210;
        let vel: Vec<[f32; 3]> =
            (0..n).map(|i| [(i % 3) as f32 * 0.7, -1.3, (i % 5) as f32 * 0.4 - 1.0]).collect();
        let out = run(&vel, &vec![2.5; n], dims);
        assert!(out.iter().all(|v| *v == 2.5));
    }

    #[test]
    fn a_blob_moves_by_v_dt() {
        let dims = [20, 12, 12];
        let n = 20 * 144;
        let at = |x: usize, y: usize, z: usize| x + 20 * (y + 12 * z);
        let mut blob = vec![0.0f32; n];
        blob[at(5, 6, 6)] = 1.0;
        blob[at(6, 6, 6)] = 0.5;
        // Whole-cell velocity: the blob moves exactly, by 3 cells along x per step.
        let vel = vec![[3.0, 0.0, 0.0]; n];
        let out = run(&vel, &blob, dims);
        assert_eq!(out[at(8, 6, 6)], 1.0);
        assert_eq!(out[at(9, 6, 6)], 0.5);
        assert_eq!(out.iter().sum::<f32>(), 1.5);
        // Half a cell: the centre of mass moves by 0.5.
        let vel = vec![[0.0, 0.0, 0.5]; n];
        let out = run(&vel, &blob, dims);
        let com = |f: &[f32]| {
            let total: f32 = f.iter().sum();
            (0..n).map(|i| f[i] * (i / 240) as f32).sum::<f32>() / total
        };
        assert!((com(&out) - (com(&blob) + 0.5)).abs() < 1e-5);
    }

    #[test]
    fn the_back_trace_is_clamped_to_the_lattice() {
        let dims = [4, 4, 4];
        let field: Vec<f32> = (0..64).map(|i| (i % 4) as f32).collect();
        let vel = vec![[100.0, f32::NAN, -1e30]; 64];
        let out = run(&vel, &field, dims);
        assert!(out.iter().all(|v| *v == 0.0), "traces land on x = 0");
    }
}
