//! 3D spectra and central slices (projection–slice theorem, eq 21).
//!
//! A volume of voxel size h is zero-padded into an N³ cube (N = padding ×
//! its largest side) with its centre voxel at index N/2, then shifted so
//! that index N/2 lands on 0 (ifftshift) before the forward FFT: the
//! rotation centre is the spatial origin, so a slice through frequency 0
//! needs no phase fix-up. The central slice perpendicular to a view
//! direction, transformed back (one inverse 2D FFT) and shifted again, is
//! the parallel projection ∫ f dl of the volume along that direction,
//! sampled on a grid of spacing h whose pixel N/2 is the rotation centre.
//!
//! rustfft is unnormalised: the forward transform is left as it is and the
//! inverse 2D transform is divided by N², so the image holds h·Σ f — the
//! line integral in world units (optical depth, for σt).

use glam::Vec3;
use rayon::prelude::*;
use rustfft::num_complex::Complex32;
use rustfft::FftPlanner;

use crate::grid::ScalarGrid;

/// How a slice reads the 3D spectrum between its samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    Nearest,
    Trilinear,
}

/// The 3D spectrum of one volume.
pub struct Spectrum {
    /// Side of the padded cube.
    pub n: usize,
    pub voxel_size: f64,
    /// x fastest, frequency index k at position k (0..n, negative
    /// frequencies wrapped).
    data: Vec<Complex32>,
}

/// Runs a 1D FFT of length `n` along one axis of an n³ cube (stride
/// `stride`), for every line.
fn fft_axis(data: &mut [Complex32], n: usize, stride: usize, inverse: bool) {
    let mut planner = FftPlanner::<f32>::new();
    let fft = if inverse { planner.plan_fft_inverse(n) } else { planner.plan_fft_forward(n) };
    let lines: Vec<usize> = (0..n * n)
        .map(|l| match stride {
            1 => l * n,
            s if s == n => (l % n) + n * n * (l / n),
            _ => l,
        })
        .collect();
    // Each line is gathered, transformed and scattered back; lines are
    // disjoint, so they can run in parallel through a copy per line.
    let results: Vec<(usize, Vec<Complex32>)> = lines
        .par_iter()
        .map(|&start| {
            let mut line: Vec<Complex32> = (0..n).map(|i| data[start + i * stride]).collect();
            fft.process(&mut line);
            (start, line)
        })
        .collect();
    for (start, line) in results {
        for (i, v) in line.into_iter().enumerate() {
            data[start + i * stride] = v;
        }
    }
}

impl Spectrum {
    /// The spectrum of `volume` zero-padded by `padding` (1 or 2).
    pub fn new(volume: &ScalarGrid, padding: usize) -> Spectrum {
        let dims = volume.dims();
        let n = padding.max(1) * dims.iter().copied().max().unwrap_or(1);
        let mut data = vec![Complex32::new(0.0, 0.0); n * n * n];
        // Volume centre voxel (dims/2) at padded index n/2, then shifted to 0.
        let wrap = |i: usize, d: usize| (i + n - d / 2) % n;
        for k in 0..dims[2] {
            for j in 0..dims[1] {
                for i in 0..dims[0] {
                    let v = volume.data()[volume.index(i, j, k)];
                    data[wrap(i, dims[0]) + n * (wrap(j, dims[1]) + n * wrap(k, dims[2]))] =
                        Complex32::new(v, 0.0);
                }
            }
        }
        for stride in [1, n, n * n] {
            fft_axis(&mut data, n, stride, false);
        }
        Spectrum { n, voxel_size: volume.voxel_size(), data }
    }

    /// The spectrum at integer frequency (x, y, z), wrapped.
    fn at(&self, x: i64, y: i64, z: i64) -> Complex32 {
        let n = self.n as i64;
        let w = |v: i64| v.rem_euclid(n) as usize;
        self.data[w(x) + self.n * (w(y) + self.n * w(z))]
    }

    /// The spectrum at fractional frequency `k`.
    fn sample(&self, k: Vec3, interp: Interpolation) -> Complex32 {
        match interp {
            Interpolation::Nearest => self.at(k.x.round() as i64, k.y.round() as i64, k.z.round() as i64),
            Interpolation::Trilinear => {
                let f = k.floor();
                let t = k - f;
                let (x, y, z) = (f.x as i64, f.y as i64, f.z as i64);
                let mut v = Complex32::new(0.0, 0.0);
                for c in 0..8 {
                    let (dx, dy, dz) = (c & 1, (c >> 1) & 1, (c >> 2) & 1);
                    let w = (if dx == 1 { t.x } else { 1.0 - t.x })
                        * (if dy == 1 { t.y } else { 1.0 - t.y })
                        * (if dz == 1 { t.z } else { 1.0 - t.z });
                    v += self.at(x + dx as i64, y + dy as i64, z + dz as i64) * w;
                }
                v
            }
        }
    }

    /// The central slice for the image plane spanned by unit, orthogonal
    /// `u` (image x) and `v` (image y): n×n samples, row-major, DC at 0.
    pub fn slice(&self, u: Vec3, v: Vec3, interp: Interpolation) -> Vec<Complex32> {
        let n = self.n;
        let half = (n / 2) as i64;
        // Slice sample (a, b): frequency a·u + b·v (signed a, b).
        let signed = |i: usize| if (i as i64) < n as i64 - half { i as i64 } else { i as i64 - n as i64 };
        // For even n the row at −n/2 also stands for +n/2. An oblique slice
        // has different values there; the average of the two keeps the slice
        // Hermitian, so the image is real. (Along an axis they are equal.)
        let nyquist = if n.is_multiple_of(2) { -half } else { i64::MIN };
        let aliases = |x: i64| if x == nyquist { vec![x, -x] } else { vec![x] };
        (0..n * n)
            .into_par_iter()
            .map(|p| {
                let (a, b) = (signed(p % n), signed(p / n));
                let (aa, bb) = (aliases(a), aliases(b));
                let mut sum = Complex32::new(0.0, 0.0);
                for &x in &aa {
                    for &y in &bb {
                        sum += self.sample(u * x as f32 + v * y as f32, interp);
                    }
                }
                sum / (aa.len() * bb.len()) as f32
            })
            .collect()
    }

    /// The parallel projection for the image plane (u, v): an n×n image of
    /// line integrals, and the largest |imaginary part| left by the inverse
    /// FFT (≈ 0 for a correct slice; a check, not a result).
    pub fn project(&self, u: Vec3, v: Vec3, interp: Interpolation) -> (Vec<f32>, f32) {
        image(self.slice(u, v, interp), self.n, self.voxel_size)
    }
}

/// The projection of `Σ weights[i]·volume_i` from the spectra of the
/// volumes (all of one size): the slices are weighted and summed in
/// frequency space, then one inverse 2D FFT — the renderer's way to combine
/// SH coefficient volumes (eq 29).
pub fn project_sum(
    spectra: &[&Spectrum],
    weights: &[f32],
    u: Vec3,
    v: Vec3,
    interp: Interpolation,
) -> (Vec<f32>, f32) {
    assert!(!spectra.is_empty() && spectra.len() == weights.len(), "one weight per spectrum");
    let n = spectra[0].n;
    assert!(spectra.iter().all(|s| s.n == n), "spectra of one size");
    let mut sum = vec![Complex32::new(0.0, 0.0); n * n];
    for (s, w) in spectra.iter().zip(weights) {
        for (a, b) in sum.iter_mut().zip(s.slice(u, v, interp)) {
            *a += b * *w;
        }
    }
    image(sum, n, spectra[0].voxel_size)
}

/// Inverse 2D FFT of a slice (DC at 0), scaled to line integrals and
/// shifted so the rotation centre is pixel n/2; also the largest
/// |imaginary part|.
fn image(mut slice: Vec<Complex32>, n: usize, voxel_size: f64) -> (Vec<f32>, f32) {
    let mut planner = FftPlanner::<f32>::new();
    let fft = planner.plan_fft_inverse(n);
    for row in slice.chunks_mut(n) {
        fft.process(row);
    }
    let mut column = vec![Complex32::new(0.0, 0.0); n];
    for x in 0..n {
        for y in 0..n {
            column[y] = slice[x + n * y];
        }
        fft.process(&mut column);
        for y in 0..n {
            slice[x + n * y] = column[y];
        }
    }
    let scale = voxel_size as f32 / (n * n) as f32;
    let mut image = vec![0.0f32; n * n];
    let mut worst_imaginary = 0.0f32;
    for y in 0..n {
        for x in 0..n {
            let c = slice[(x + n - n / 2) % n + n * ((y + n - n / 2) % n)] * scale;
            image[x + n * y] = c.re;
            worst_imaginary = worst_imaginary.max(c.im.abs());
        }
    }
    (image, worst_imaginary)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn volume(dims: [usize; 3]) -> ScalarGrid {
        let data = (0..dims.iter().product::<usize>()).map(|i| ((i * 7919) % 13) as f32 * 0.1).collect();
        ScalarGrid::from_vec(dims, 0.5, [0.0; 3], data).unwrap()
    }

    /// Brute force: h·Σ along `axis` at each (u, v) pixel, with the volume's
    /// centre voxel at pixel n/2.
    fn line_sums(vol: &ScalarGrid, n: usize, uaxis: usize, vaxis: usize) -> Vec<f32> {
        let d = vol.dims();
        let mut img = vec![0.0f32; n * n];
        for k in 0..d[2] {
            for j in 0..d[1] {
                for i in 0..d[0] {
                    let p = [i, j, k];
                    let x = p[uaxis] + n / 2 - d[uaxis] / 2;
                    let y = p[vaxis] + n / 2 - d[vaxis] / 2;
                    img[x + n * y] += vol.voxel_size() as f32 * vol.data()[vol.index(i, j, k)];
                }
            }
        }
        img
    }

    #[test]
    fn axis_views_equal_the_line_sums_for_odd_even_and_prime_sizes() {
        for dims in [[8, 8, 8], [7, 7, 7], [5, 6, 7], [11, 4, 9]] {
            let vol = volume(dims);
            for padding in [1, 2] {
                let s = Spectrum::new(&vol, padding);
                for (u, v, ua, va) in
                    [(Vec3::X, Vec3::Y, 0, 1), (Vec3::Y, Vec3::Z, 1, 2), (Vec3::X, Vec3::Z, 0, 2)]
                {
                    let want = line_sums(&vol, s.n, ua, va);
                    for interp in [Interpolation::Nearest, Interpolation::Trilinear] {
                        let (img, imag) = s.project(u, v, interp);
                        let peak = want.iter().cloned().fold(0.0, f32::max);
                        let err = img.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
                        assert!(
                            err <= 1e-5 * peak.max(1.0),
                            "{dims:?} pad {padding} {u:?} {v:?} {interp:?}: {err}"
                        );
                        assert!(imag <= 1e-5 * peak.max(1.0), "imaginary part {imag}");
                    }
                }
            }
        }
    }

    /// Brute force for any view: march each pixel's ray through the
    /// trilinearly interpolated volume (zero outside) in steps of h/8.
    fn ray_marched(vol: &ScalarGrid, n: usize, u: Vec3, v: Vec3) -> Vec<f32> {
        let d = vol.dims();
        let h = vol.voxel_size() as f32;
        let w = u.cross(v);
        let at = |p: Vec3| -> f32 {
            // p in voxel units, the centre voxel at the origin.
            let q = p + Vec3::new((d[0] / 2) as f32, (d[1] / 2) as f32, (d[2] / 2) as f32);
            let f = q.floor();
            let t = q - f;
            let mut s = 0.0;
            for c in 0..8 {
                let o = [c & 1, (c >> 1) & 1, (c >> 2) & 1];
                let idx = [f.x as i64 + o[0] as i64, f.y as i64 + o[1] as i64, f.z as i64 + o[2] as i64];
                if (0..3).all(|a| idx[a] >= 0 && idx[a] < d[a] as i64) {
                    let wt = (0..3).map(|a| if o[a] == 1 { t[a] } else { 1.0 - t[a] }).product::<f32>();
                    s += wt * vol.data()[vol.index(idx[0] as usize, idx[1] as usize, idx[2] as usize)];
                }
            }
            s
        };
        let reach = n as f32;
        (0..n * n)
            .map(|p| {
                let (x, y) = ((p % n) as f32 - (n / 2) as f32, (p / n) as f32 - (n / 2) as f32);
                let mut sum = 0.0;
                let steps = (reach * 8.0) as usize;
                for s in 0..steps {
                    let t = -reach / 2.0 + (s as f32 + 0.5) / 8.0;
                    sum += at(u * x + v * y + w * t);
                }
                sum * h / 8.0
            })
            .collect()
    }

    #[test]
    fn oblique_views_match_the_ray_marched_line_integral() {
        // A smooth blob, so the comparison measures the method, not aliasing.
        let n = 12;
        let data = (0..n * n * n)
            .map(|i| {
                let p =
                    Vec3::new((i % n) as f32, ((i / n) % n) as f32, (i / (n * n)) as f32) - Vec3::splat(6.0);
                (-(p.length_squared()) / 6.0).exp()
            })
            .collect();
        let vol = ScalarGrid::from_vec([n; 3], 1.0, [0.0; 3], data).unwrap();
        let view = Vec3::new(0.3, -0.5, 0.81).normalize();
        let u = view.any_orthonormal_vector();
        let v = view.cross(u);
        // Measured: 0.052, 0.042 and 0.051 of the peak (part of it is the
        // reference's own trilinear interpolation); bounds with 1.5× room.
        for (padding, interp, bound) in [
            (1, Interpolation::Trilinear, 0.08),
            (2, Interpolation::Trilinear, 0.065),
            (2, Interpolation::Nearest, 0.08),
        ] {
            let s = Spectrum::new(&vol, padding);
            let (img, imag) = s.project(u, v, interp);
            let want = ray_marched(&vol, s.n, u, v);
            let peak = want.iter().cloned().fold(0.0, f32::max);
            let err = img.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max) / peak;
            println!(
                "padding {padding} {interp:?}: max error {err:.4} of the peak, |imaginary| {:.1e}",
                imag / peak
            );
            assert!(err < bound, "padding {padding} {interp:?}: {err}");
            assert!(imag < 1e-5 * peak, "imaginary part {imag}");
        }
    }

    #[test]
    fn projection_is_linear_and_weighting_in_frequency_equals_weighting_images() {
        let a = volume([9, 9, 9]);
        let b = ScalarGrid::from_vec(
            [9, 9, 9],
            0.5,
            [0.0; 3],
            (0..729).map(|i| ((i * 31) % 17) as f32 * 0.05).collect(),
        )
        .unwrap();
        let sum = ScalarGrid::from_vec(
            [9, 9, 9],
            0.5,
            [0.0; 3],
            a.data().iter().zip(b.data()).map(|(x, y)| 0.7 * x - 1.3 * y).collect(),
        )
        .unwrap();
        let view = Vec3::new(-0.2, 0.6, 0.77).normalize();
        let u = view.any_orthonormal_vector();
        let v = view.cross(u);
        for padding in [1, 2] {
            let (sa, sb, ss) =
                (Spectrum::new(&a, padding), Spectrum::new(&b, padding), Spectrum::new(&sum, padding));
            for interp in [Interpolation::Nearest, Interpolation::Trilinear] {
                let (ia, _) = sa.project(u, v, interp);
                let (ib, _) = sb.project(u, v, interp);
                let (of_sum, _) = ss.project(u, v, interp);
                let (weighted, imag) = project_sum(&[&sa, &sb], &[0.7, -1.3], u, v, interp);
                let peak = of_sum.iter().map(|x| x.abs()).fold(0.0, f32::max);
                for p in 0..ia.len() {
                    let after = 0.7 * ia[p] - 1.3 * ib[p];
                    // The render of the sum is the sum of the renders...
                    assert!((of_sum[p] - after).abs() <= 1e-4 * peak, "pad {padding} {interp:?} pixel {p}");
                    // ...and weighting slices before the inverse FFT equals
                    // weighting the images after it.
                    assert!((weighted[p] - after).abs() <= 1e-4 * peak, "pad {padding} {interp:?} pixel {p}");
                }
                assert!(imag <= 1e-5 * peak, "imaginary part {imag}");
            }
        }
    }
}
