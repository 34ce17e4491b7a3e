//! A ray-marched reference renderer of the lit-cloud model.
//!
//! The Fourier renderer is fast because it never looks along a ray: it
//! projects σt and the view-weighted light in frequency space, which gives
//! line integrals and nothing else, so it cannot occlude and stands ψ in for
//! the transmittance to the eye. To know what that costs, something has to
//! render the *same* field without those shortcuts. This file does so by
//! brute force, O(W·H·N) per frame, so the difference between its image and
//! the Fourier one is the Fourier method's error and nothing else:
//!
//! - [`Occlusion::Psi`] computes what the Fourier method approximates (ψ
//!   weights, no occlusion, background behind e^{−τ}); the difference
//!   isolates the frequency-space part (interpolation in the spectrum,
//!   padding, replicas).
//! - [`Occlusion::Exact`] uses the true transmittance; the difference to
//!   `Psi` is what ψ itself costs.
//!
//! The field is the one the Fourier projection integrates: σt and the source
//! σs·J (the product per voxel) each trilinear between voxel centres, and zero outside the lattice (zero padding, not clamping,
//! since the padded FFT cube is zero there). Its support is therefore the
//! voxel centres ± h, half a voxel wider than [`Cloud::bounds`] on every
//! side; marching only `bounds()` would drop h·σ/8 of optical depth at each
//! face and break τ = h·Σσ along an axis, which the Fourier image satisfies.
//!
//! Each step treats σt and S as constant and integrates them exactly, so a
//! step that is optically thick still returns its full, bounded light
//! instead of overshooting as a plain Riemann sum would. Optical depth is
//! accumulated and exponentiated, never multiplied as transmittances
//! (e^{−τ} underflows f32 past τ ≈ 87: docs/conventions.md, Numerical hard
//! cases), and in f64 so long rays do not lose the small late contributions.

use glam::Vec3;
use rayon::prelude::*;

use super::camera::{self, Camera};
use super::cloud::{psi, ChordScope, Cloud};
use super::picture::Frame;
use crate::light::sh;

/// What stands for the transmittance to the eye.
#[derive(Clone, Debug, PartialEq)]
pub enum Occlusion {
    /// exp(−∫σt) from the sample to the eye: the true model.
    Exact,
    /// The Fourier renderer's stand-in: each cloud's source weighted by
    /// `psi(σt(x), chords[cloud])` instead of the transmittance (no occlusion
    /// at all, as in the Fourier method); background still attenuated by
    /// exp(−τ_total). A cloud without a chord (the list is short) gets
    /// chord 0, i.e. ψ = 1.
    Psi { chords: Vec<f32> },
    /// The Fourier preview's `Depth::Psi` as it is: like `Psi`, but each
    /// point's chord is sampled (trilinearly) from its cloud's chord field
    /// ([`Cloud::chord_field`] with this threshold and scope), so several
    /// clouds in one lattice each get their own.
    PsiField { threshold: f32, scope: ChordScope },
}

/// The chord ψ uses along a ray through one cloud.
enum Chord {
    Fixed(f32),
    /// Per voxel, sampled like σt.
    Field(Vec<f32>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Settings {
    /// Steps per voxel of the finest cloud on a stretch of ray (0 counts as 1).
    pub steps_per_voxel: usize,
    pub occlusion: Occlusion,
}

impl Default for Settings {
    fn default() -> Settings {
        Settings { steps_per_voxel: 4, occlusion: Occlusion::Exact }
    }
}

/// One cloud made ready for one view: the light it sends along the view
/// direction is linear in the coefficients, so it is summed once per frame
/// into a colour per voxel rather than per sample and coefficient.
struct Prepared {
    dims: [usize; 3],
    /// World position of voxel (0, 0, 0).
    origin: Vec3,
    h: f32,
    /// Where the zero-padded trilinear field can be nonzero: centres ± h.
    lo: Vec3,
    hi: Vec3,
    albedo: f32,
    chord: Chord,
    /// Per voxel `[σt, σt·q_r, σt·q_g, σt·q_b]` with q = Σ_light
    /// colour·Σ_k w_k·c_k: the source is interpolated as the product the
    /// Fourier projection holds per voxel, not as σt and q apart (whose
    /// product fades the light at every edge twice: −15% on the default
    /// cloudscape against Cycles). Interleaved so that one sample reads one
    /// cache line per corner.
    cells: Vec<[f32; 4]>,
}

impl Prepared {
    fn new(cloud: &Cloud, view: Vec3, chord: Chord) -> Prepared {
        let grid = &cloud.sigma_t;
        let dims = grid.dims();
        let h = cloud.voxel_size();
        let origin = Vec3::from_array(grid.origin().map(|c| c as f32));
        let last = origin + Vec3::from_array(dims.map(|n| n.saturating_sub(1) as f32)) * h;
        // phase_weights asserts a supported band count in debug builds; a
        // cloud outside it (only possible when built by hand) sends no light.
        let weights =
            if (1..=sh::MAX_BANDS).contains(&cloud.bands) { cloud.phase_weights(view) } else { Vec::new() };
        // Coefficient volumes that do not share the σt lattice (again only
        // possible by hand) cannot be read on it and are left out.
        let lights: Vec<_> = cloud
            .lights
            .iter()
            .map(|l| {
                let coefficients: Vec<_> = l
                    .coefficients
                    .iter()
                    .zip(&weights)
                    .filter(|(c, _)| c.dims() == dims && c.len() == grid.len())
                    .map(|(c, &w)| (c.data(), w))
                    .collect();
                (l.color, coefficients)
            })
            .collect();
        let sun = cloud
            .sun
            .as_ref()
            .filter(|s| s.transmittance.dims() == dims)
            .map(|s| (s.color, cloud.sun_weight(view), s.transmittance.data()));
        let cells = grid
            .data()
            .par_iter()
            .enumerate()
            .map(|(n, &sigma)| {
                let mut q = [0.0f32; 3];
                if let Some((color, weight, t)) = sun {
                    for ch in 0..3 {
                        q[ch] += color[ch] * weight * t[n];
                    }
                }
                for (color, coefficients) in &lights {
                    let radiance: f32 = coefficients.iter().map(|(c, w)| w * c[n]).sum();
                    for ch in 0..3 {
                        q[ch] += color[ch] * radiance;
                    }
                }
                [sigma, sigma * q[0], sigma * q[1], sigma * q[2]]
            })
            .collect();
        Prepared {
            dims,
            origin,
            h,
            lo: origin - Vec3::splat(h),
            hi: last + Vec3::splat(h),
            albedo: cloud.albedo,
            chord,
            cells,
        }
    }

    /// `[σt, q]` at world point `p`, trilinear with the lattice padded by
    /// zeros.
    #[inline]
    fn sample(&self, p: Vec3) -> [f32; 4] {
        let f = (p - self.origin) / self.h;
        let axis = |a: usize| taps(f[a], self.dims[a], Edge::Zero);
        let (x, y, z) = (axis(0), axis(1), axis(2));
        let [nx, ny, _] = self.dims;
        let mut out = [0.0f32; 4];
        for &(k, wz) in &z {
            for &(j, wy) in &y {
                let wyz = wy * wz;
                if wyz == 0.0 {
                    continue;
                }
                for &(i, wx) in &x {
                    let w = wx * wyz;
                    if w != 0.0 {
                        let c = self.cells[i + nx * (j + ny * k)];
                        for (o, v) in out.iter_mut().zip(c) {
                            *o += w * v;
                        }
                    }
                }
            }
        }
        out
    }

    /// The chord at `p`: the cloud's one chord, or its field trilinearly
    /// (the taps [`Prepared::sample`] uses).
    #[inline]
    fn chord_at(&self, p: Vec3) -> f32 {
        let field = match &self.chord {
            Chord::Fixed(c) => return *c,
            Chord::Field(f) => f,
        };
        let f = (p - self.origin) / self.h;
        // Clamped rather than zero-padded: the chord is not a density.
        let axis = |a: usize| taps(f[a], self.dims[a], Edge::Clamp);
        let (x, y, z) = (axis(0), axis(1), axis(2));
        let [nx, ny, _] = self.dims;
        let mut out = 0.0f32;
        for &(k, wz) in &z {
            for &(j, wy) in &y {
                for &(i, wx) in &x {
                    out += wx * wy * wz * field[i + nx * (j + ny * k)];
                }
            }
        }
        out
    }
}

/// What a trilinear tap beyond the lattice reads.
#[derive(Clone, Copy)]
enum Edge {
    /// Zero: a valid index with weight 0.
    Zero,
    /// The nearest voxel inside.
    Clamp,
}

/// The two neighbouring voxel centres of index-space coordinate `f` along
/// an axis of `n` voxels, with their trilinear weights.
#[inline]
fn taps(f: f32, n: usize, edge: Edge) -> [(usize, f32); 2] {
    let fl = f.floor();
    let t = f - fl;
    let (i, n) = (fl as i64, n as i64);
    let tap = |i: i64, w: f32| match edge {
        Edge::Zero if !(0..n).contains(&i) => (0, 0.0),
        Edge::Zero => (i as usize, w),
        Edge::Clamp => (i.clamp(0, n - 1) as usize, w),
    };
    [tap(i, 1.0 - t), tap(i + 1, t)]
}

/// (1 − e^{−x})/x, the mean transmittance across a step of optical depth x,
/// with the series where the quotient would cancel.
fn step_mean(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        1.0 - x / 2.0
    } else {
        -(-x).exp_m1() / x
    }
}

/// One pixel: its radiance and optical depth. `hits` is scratch space.
fn march(
    clouds: &[Prepared],
    origin: Vec3,
    dir: Vec3,
    steps_per_voxel: usize,
    exact: bool,
    hits: &mut Vec<(f32, f32, usize)>,
) -> ([f64; 3], f64) {
    hits.clear();
    hits.extend(
        clouds
            .iter()
            .enumerate()
            .filter_map(|(c, p)| camera::slab(origin, dir, p.lo, p.hi).map(|(a, b)| (a, b, c))),
    );
    hits.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (mut light, mut tau) = ([0.0f64; 3], 0.0f64);
    let mut first = 0;
    while first < hits.len() {
        // The union of overlapping stretches, marched at the finest h in it.
        let (start, mut end, mut h) = (hits[first].0, hits[first].1, clouds[hits[first].2].h);
        let mut last = first + 1;
        while last < hits.len() && hits[last].0 < end {
            end = end.max(hits[last].1);
            h = h.min(clouds[hits[last].2].h);
            last += 1;
        }
        let group = &hits[first..last];
        first = last;
        // Whole steps filling the stretch; the slack keeps a length that is
        // a whole number of steps up to rounding from gaining a sliver step,
        // so that along an axis step ends fall on voxel centres.
        let step = h / steps_per_voxel as f32;
        let n = (((end - start) / step) as f64 - 1e-3).ceil().max(1.0) as usize;
        let ds = (end - start) / n as f32;
        for i in 0..n {
            let s = start + (i as f32 + 0.5) * ds;
            let p = origin + dir * s;
            let (mut sigma, mut source) = (0.0f64, [0.0f64; 3]);
            let mut psi_light = [0.0f64; 3];
            for &(near, far, c) in group {
                if s <= near || s >= far {
                    continue;
                }
                let cloud = &clouds[c];
                let [sig, sq @ ..] = cloud.sample(p);
                if sig == 0.0 {
                    continue;
                }
                let albedo = cloud.albedo as f64;
                sigma += sig as f64;
                if exact {
                    for ch in 0..3 {
                        source[ch] += albedo * sq[ch] as f64;
                    }
                } else {
                    let weight = psi(sig, cloud.chord_at(p)) as f64 * albedo;
                    for ch in 0..3 {
                        psi_light[ch] += weight * sq[ch] as f64;
                    }
                }
            }
            let x = sigma * ds as f64;
            if exact {
                let weight = ds as f64 * (-tau).exp() * step_mean(x);
                for ch in 0..3 {
                    light[ch] += source[ch] * weight;
                }
            } else {
                for ch in 0..3 {
                    light[ch] += psi_light[ch] * ds as f64;
                }
            }
            tau += x;
        }
    }
    (light, tau)
}

/// Renders the clouds (any number, possibly overlapping in world space)
/// through `camera`.
pub fn render(clouds: &[Cloud], camera: &Camera, settings: &Settings) -> Frame {
    let (width, height, background) = (camera.width, camera.height, camera.background);
    let dir = camera.direction.normalize_or_zero();
    if width == 0 || height == 0 || dir == Vec3::ZERO || !dir.is_finite() {
        // Nothing to march along (or nothing to fill).
        return Frame::new(width, height, background);
    }
    let exact = settings.occlusion == Occlusion::Exact;
    let chord = |c: usize, cloud: &Cloud| match &settings.occlusion {
        Occlusion::Exact => Chord::Fixed(0.0),
        Occlusion::Psi { chords } => Chord::Fixed(chords.get(c).copied().unwrap_or(0.0)),
        Occlusion::PsiField { threshold, scope } => {
            Chord::Field(cloud.chord_field(*threshold, *scope).chords)
        }
    };
    let prepared: Vec<Prepared> =
        clouds.iter().enumerate().map(|(c, cloud)| Prepared::new(cloud, dir, chord(c, cloud))).collect();
    let steps_per_voxel = settings.steps_per_voxel.max(1);
    let mut frame = Frame::new(width, height, background);
    frame.rgb.par_chunks_mut(width).zip(frame.tau.par_chunks_mut(width)).enumerate().for_each(
        |(row, (rgb, tau))| {
            let mut hits = Vec::with_capacity(prepared.len());
            for x in 0..width {
                let origin = camera.pixel_centre(x, row);
                let (light, depth) = march(&prepared, origin, dir, steps_per_voxel, exact, &mut hits);
                let t = (-depth).exp();
                rgb[x] = [0, 1, 2].map(|ch| (light[ch] + t * background[ch] as f64) as f32);
                tau[x] = depth as f32;
            }
        },
    );
    frame
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grid::ScalarGrid;
    use crate::render::cloud::LightVolumes;

    /// Y_00, written out rather than taken from `sh` so the tests check the
    /// phase weighting too.
    const Y00: f64 = 0.282_094_791_773_878_14;

    fn lattice(dims: [usize; 3], h: f64, origin: [f64; 3], f: impl Fn([usize; 3]) -> f32) -> ScalarGrid {
        let mut g = ScalarGrid::new(dims, h, origin).unwrap();
        for n in 0..g.len() {
            let v = f(g.coords(n));
            g.data_mut()[n] = v;
        }
        g
    }

    fn lit(
        sigma_t: ScalarGrid,
        albedo: f32,
        g: f32,
        bands: usize,
        lights: Vec<([f32; 3], Vec<ScalarGrid>)>,
    ) -> Cloud {
        Cloud {
            name: "test".into(),
            sigma_t,
            albedo,
            g,
            truncation: crate::light::delta_m::Truncation::none(albedo, g),
            bands,
            sun: None,
            lights: lights
                .into_iter()
                .map(|(color, coefficients)| LightVolumes { name: "sun".into(), color, coefficients })
                .collect(),
        }
    }

    /// A box of constant σt lit by a constant c_0 (1 band, g = 0, white).
    fn homogeneous(dims: [usize; 3], h: f64, origin: [f64; 3], sigma: f32, c0: f32, albedo: f32) -> Cloud {
        lit(
            lattice(dims, h, origin, |_| sigma),
            albedo,
            0.0,
            1,
            vec![([1.0; 3], vec![lattice(dims, h, origin, |_| c0)])],
        )
    }

    fn box_centre(cloud: &Cloud) -> Vec3 {
        let (lo, hi) = cloud.bounds();
        (lo + hi) / 2.0
    }

    /// Along an axis through the interior of a box of `n` voxels the
    /// trilinear, zero-padded profile (relative to its plateau) ramps from 0
    /// at one h before the first centre to 1 at it, stays 1 to the last
    /// centre and ramps back to 0 one h beyond. Returns the profile and its
    /// integral from the start, at x measured from the first centre.
    fn profile(x: f64, n: usize, h: f64) -> (f64, f64) {
        let end = (n - 1) as f64 * h;
        if x <= -h {
            (0.0, 0.0)
        } else if x <= 0.0 {
            ((x + h) / h, (x + h).powi(2) / (2.0 * h))
        } else if x <= end {
            (1.0, h / 2.0 + x)
        } else if x <= end + h {
            let u = x - end;
            (1.0 - u / h, h / 2.0 + end + u - u * u / (2.0 * h))
        } else {
            (0.0, n as f64 * h)
        }
    }

    /// ∫ weight(σ(x), τ(x))·albedo·(σ·c0)(x)·Y00 dx through the box, for σ
    /// and the product σ·c0 each following [`profile`]: midpoint rule,
    /// 200 000 steps.
    fn along_axis(
        n: usize,
        h: f64,
        sigma: f64,
        c0: f64,
        albedo: f64,
        weight: impl Fn(f64, f64) -> f64,
    ) -> f64 {
        let steps = 200_000;
        let (a, b) = (-h, n as f64 * h);
        let dx = (b - a) / steps as f64;
        (0..steps)
            .map(|i| {
                let (p, integral) = profile(a + (i as f64 + 0.5) * dx, n, h);
                weight(sigma * p, sigma * integral) * albedo * sigma * p * Y00 * c0 * dx
            })
            .sum()
    }

    /// Views along each axis (one reversed) with the camera's up, and the
    /// axis the view runs along.
    fn axis_views() -> [(Vec3, Vec3, usize); 3] {
        [(Vec3::X, Vec3::Z, 0), (Vec3::NEG_Y, Vec3::Z, 1), (Vec3::Z, Vec3::Y, 2)]
    }

    fn rel(a: f64, b: f64) -> f64 {
        (a - b).abs() / b.abs()
    }

    #[test]
    fn homogeneous_box_matches_the_trilinear_profile_along_each_axis() {
        let (dims, h, sigma, c0, albedo) = ([8, 6, 7], 0.5, 0.6f32, 2.0f32, 0.8f32);
        let background = [0.2, 0.3, 0.4];
        let cloud = homogeneous(dims, h, [0.3, -1.0, 2.0], sigma, c0, albedo);
        // Step ends fall on the kinks, and σ and S ∝ σ·c0 are linear between
        // them: the midpoint rule is exact for τ, and for the light its error
        // is second order in the ramps' optical depth, 2e-7 here at 4 and at
        // 16 steps per voxel.
        let errors = [4, 16].map(|steps_per_voxel| {
            let (mut worst_tau, mut worst_light) = (0.0f64, 0.0f64);
            for (dir, up, axis) in axis_views() {
                // 3×3 pixels half a voxel apart about the centre: all within
                // the lateral plateau (no more than h·(n−1)/2 from the centre).
                let mut cam = Camera::looking(dir, up, box_centre(&cloud), 3, 3, 0.5);
                cam.background = background;
                let settings = Settings { steps_per_voxel, occlusion: Occlusion::Exact };
                let frame = render(std::slice::from_ref(&cloud), &cam, &settings);
                let n = dims[axis];
                // The ramps at both ends add h/2 each to the plateau's (n − 1)·h.
                let tau = (sigma * n as f32) as f64 * h;
                let scattered = along_axis(n, h, sigma as f64, c0 as f64, albedo as f64, |_, t| (-t).exp());
                for (rgb, &t) in frame.rgb.iter().zip(&frame.tau) {
                    worst_tau = worst_tau.max(rel(t as f64, tau));
                    for ch in 0..3 {
                        let want = scattered + (-tau).exp() * background[ch] as f64;
                        worst_light = worst_light.max(rel(rgb[ch] as f64, want));
                    }
                }
            }
            println!(
                "homogeneous box, {steps_per_voxel} steps/voxel: tau error {worst_tau:.2e}, \
                 radiance error {worst_light:.2e} (relative)"
            );
            (worst_tau, worst_light)
        });
        let [(tau4, light4), (tau16, light16)] = errors;
        assert!(tau4.max(tau16) < 1e-5, "tau {tau4} {tau16}");
        assert!(light4.max(light16) < 1e-5, "radiance {light4} {light16}");
    }

    #[test]
    fn empty_space_shows_exactly_the_background() {
        let dims = [5, 4, 3];
        let empty = lit(
            lattice(dims, 1.0, [0.0; 3], |_| 0.0),
            1.0,
            0.5,
            2,
            vec![(
                [1.0, 0.5, 0.25],
                (0..4).map(|k| lattice(dims, 1.0, [0.0; 3], |_| 1.0 + k as f32)).collect(),
            )],
        );
        let mut cam = Camera::looking(Vec3::new(0.2, 1.0, -0.3), Vec3::Z, box_centre(&empty), 6, 5, 0.8);
        cam.background = [0.1, 0.7, 3.0];
        for occlusion in [Occlusion::Exact, Occlusion::Psi { chords: vec![2.0] }] {
            let frame =
                render(std::slice::from_ref(&empty), &cam, &Settings { steps_per_voxel: 4, occlusion });
            assert_eq!(frame, Frame::new(6, 5, cam.background));
        }
    }

    #[test]
    fn odd_inputs_render_without_panicking() {
        let mut cam = Camera::looking(Vec3::X, Vec3::Z, Vec3::ZERO, 3, 3, 1.0);
        cam.background = [0.5; 3];
        // No clouds at all.
        assert_eq!(render(&[], &cam, &Settings::default()), Frame::new(3, 3, cam.background));
        // One voxel: its hat profile integrates to σ·h along the ray through
        // its centre, and rays one voxel off miss it.
        let one = homogeneous([1, 1, 1], 1.0, [0.0; 3], 0.7, 1.0, 0.5);
        let frame = render(std::slice::from_ref(&one), &cam, &Settings::default());
        assert!((frame.tau[4] - 0.7).abs() < 1e-5, "{}", frame.tau[4]);
        assert_eq!((frame.tau[0], frame.rgb[0]), (0.0, cam.background));
        // Rays missing everything, zero steps, a short chord list, a zero-sized image, no direction.
        let far = Camera { centre: Vec3::new(0.0, 50.0, 0.0), ..cam };
        assert_eq!(
            render(std::slice::from_ref(&one), &far, &Settings::default()),
            Frame::new(3, 3, cam.background)
        );
        let odd = Settings { steps_per_voxel: 0, occlusion: Occlusion::Psi { chords: vec![] } };
        assert!(render(&[one.clone(), one.clone()], &cam, &odd).rgb.iter().flatten().all(|v| v.is_finite()));
        assert!(render(std::slice::from_ref(&one), &Camera { width: 0, ..cam }, &Settings::default())
            .rgb
            .is_empty());
        let nowhere = Camera { direction: Vec3::ZERO, ..cam };
        assert_eq!(
            render(std::slice::from_ref(&one), &nowhere, &Settings::default()),
            Frame::new(3, 3, cam.background)
        );
        // A flat cloud, a band count sh cannot evaluate, mismatched coefficient volumes.
        let mut flat = homogeneous([4, 1, 4], 1.0, [-1.5, 0.0, -1.5], 1e4, 1.0, 1.0);
        flat.bands = 99;
        flat.lights[0].coefficients.push(lattice([2, 2, 2], 1.0, [0.0; 3], |_| 1.0));
        let frame =
            render(&[flat], &Camera::looking(Vec3::Y, Vec3::Z, Vec3::ZERO, 3, 3, 1.0), &Settings::default());
        assert!(frame.rgb.iter().flatten().chain(&frame.tau).all(|v| v.is_finite()));
    }

    #[test]
    fn psi_mode_matches_its_closed_form_and_exact_in_the_thin_limit() {
        let (dims, h, c0, albedo, chord) = ([8, 6, 7], 0.5, 2.0f32, 0.8f32, 3.0f32);
        let background = [0.2, 0.3, 0.4];
        let psi_of = |s: f64| {
            if s * chord as f64 == 0.0 {
                1.0
            } else {
                -(-s * chord as f64).exp_m1() / (s * chord as f64)
            }
        };
        let psi_settings =
            |steps_per_voxel| Settings { steps_per_voxel, occlusion: Occlusion::Psi { chords: vec![chord] } };
        // Against ∫ψ(σ(x))·S(x) dx + e^{−τ}·background on the box of the first
        // test, at 16 steps per voxel for the reason given there.
        let sigma = 0.6f32;
        let cloud = homogeneous(dims, h, [0.3, -1.0, 2.0], sigma, c0, albedo);
        let mut worst = 0.0f64;
        for (dir, up, axis) in axis_views() {
            let mut cam = Camera::looking(dir, up, box_centre(&cloud), 3, 3, 0.5);
            cam.background = background;
            let frame = render(std::slice::from_ref(&cloud), &cam, &psi_settings(16));
            let n = dims[axis];
            let tau = (sigma * n as f32) as f64 * h;
            let scattered = along_axis(n, h, sigma as f64, c0 as f64, albedo as f64, |s, _| psi_of(s));
            for rgb in &frame.rgb {
                for ch in 0..3 {
                    worst = worst.max(rel(rgb[ch] as f64, scattered + (-tau).exp() * background[ch] as f64));
                }
            }
        }
        // Optically thin: both stand-ins for the transmittance are 1 − O(σℓ).
        let thin = homogeneous(dims, h, [0.3, -1.0, 2.0], 1e-5, c0, albedo);
        let cam = Camera::looking(Vec3::new(0.4, 0.7, -0.3), Vec3::Z, box_centre(&thin), 6, 6, 0.5);
        let exact = render(std::slice::from_ref(&thin), &cam, &Settings::default());
        let psi = render(std::slice::from_ref(&thin), &cam, &psi_settings(4));
        let thin_worst = exact
            .rgb
            .iter()
            .flatten()
            .zip(psi.rgb.iter().flatten())
            .filter(|(e, _)| **e > 0.0)
            .map(|(&e, &p)| rel(p as f64, e as f64))
            .fold(0.0, f64::max);
        assert!(exact.rgb[3 * 6 + 3][0] > 0.0, "the thin box is in view");
        println!("psi: closed-form error {worst:.2e}, thin-limit psi vs exact {thin_worst:.2e} (relative)");
        assert!(worst < 1e-3, "closed form {worst}");
        assert!(thin_worst < 1e-4, "thin limit {thin_worst}");
    }

    /// A smooth, heterogeneous, coloured cloud with 2 bands and g ≠ 0.
    fn textured(dims: [usize; 3], h: f64, origin: [f64; 3], phase: f32) -> Cloud {
        let wave = move |[i, j, k]: [usize; 3], a: f32| {
            ((i as f32 * 0.7 + j as f32 * 0.4 - k as f32 * 0.3) * a + phase).sin()
        };
        let sigma = lattice(dims, h, origin, |c| 0.9 + 0.6 * wave(c, 1.0));
        let coefficients = |scale: f32| -> Vec<ScalarGrid> {
            (0..4)
                .map(|k| {
                    lattice(dims, h, origin, |c| {
                        scale * (if k == 0 { 1.5 } else { 0.3 }) * (1.0 + 0.5 * wave(c, 0.5 + k as f32))
                    })
                })
                .collect()
        };
        lit(
            sigma,
            0.9,
            0.4,
            2,
            vec![([1.0, 0.9, 0.8], coefficients(1.0)), ([0.2, 0.3, 0.6], coefficients(0.4))],
        )
    }

    #[test]
    fn a_cloud_behind_another_is_composited_behind_its_transmittance() {
        let near = textured([8, 7, 6], 0.5, [0.0, 0.0, 0.0], 0.0);
        let far = textured([10, 9, 8], 0.4, [12.0, -0.5, -0.3], 1.3);
        let mut cam =
            Camera::looking(Vec3::new(1.0, 0.05, 0.03), Vec3::Z, Vec3::new(8.0, 1.5, 1.3), 8, 8, 0.5);
        cam.background = [0.3, 0.5, 0.9];
        let settings = Settings::default();
        let both = render(&[far.clone(), near.clone()], &cam, &settings);
        let a = render(std::slice::from_ref(&near), &cam, &settings);
        let b = render(std::slice::from_ref(&far), &cam, &settings);
        let mut worst = 0.0f64;
        let mut overlapping = 0;
        for p in 0..64 {
            let t_near = (-(a.tau[p] as f64)).exp();
            overlapping += usize::from(a.tau[p] > 0.0 && b.tau[p] > 0.0);
            let tau = a.tau[p] as f64 + b.tau[p] as f64;
            worst = worst.max((both.tau[p] as f64 - tau).abs() / tau.max(1e-6));
            for ch in 0..3 {
                let bg = cam.background[ch] as f64;
                let want = a.rgb[p][ch] as f64 - t_near * bg + t_near * b.rgb[p][ch] as f64;
                worst = worst.max(rel(both.rgb[p][ch] as f64, want));
            }
        }
        println!("compositing: {overlapping} pixels see both clouds, error {worst:.2e} (relative)");
        assert!(overlapping > 20, "only {overlapping} pixels see both clouds");
        assert!(worst < 1e-4, "{worst}");
    }

    #[test]
    fn coincident_clouds_add_their_extinction_and_light() {
        // Two clouds of half the σt each send what one of the full σt does.
        let whole = textured([6, 5, 7], 0.5, [1.0, 2.0, 3.0], 0.4);
        let mut half = whole.clone();
        half.sigma_t.data_mut().iter_mut().for_each(|s| *s *= 0.5);
        let cam = Camera::looking(Vec3::new(-0.3, 0.8, 0.5), Vec3::Z, box_centre(&whole), 7, 7, 0.5);
        let one = render(std::slice::from_ref(&whole), &cam, &Settings::default());
        let two = render(&[half.clone(), half], &cam, &Settings::default());
        let worst = one
            .rgb
            .iter()
            .flatten()
            .chain(&one.tau)
            .zip(two.rgb.iter().flatten().chain(&two.tau))
            .map(|(&a, &b)| (a - b).abs() as f64 / (a.abs() as f64).max(1e-6))
            .fold(0.0, f64::max);
        assert!(worst < 1e-5, "{worst}");
    }

    #[test]
    fn oblique_optical_depth_of_a_blob_matches_a_brute_force_sum() {
        let (n, h, origin) = (12usize, 0.5f64, [1.0, -2.0, 0.5]);
        let blob = |[i, j, k]: [usize; 3]| {
            let r2 = [i, j, k].iter().map(|&c| (c as f64 - 5.5).powi(2)).sum::<f64>();
            (2.0 * (-r2 / 6.0).exp()) as f32
        };
        let cloud = homogeneous([n; 3], h, origin, 0.0, 0.0, 1.0);
        let cloud = Cloud { sigma_t: lattice([n; 3], h, origin, blob), ..cloud };
        let view = Vec3::new(0.3, -0.5, 0.81).normalize();
        let cam = Camera::framing(view, Vec3::Z, &[cloud.bounds()], None, 16, 16, 0.0, 0.1);
        let frame = render(std::slice::from_ref(&cloud), &cam, &Settings::default());
        // Zero-padded trilinear interpolation written out again, in f64.
        let sigma = |p: [f64; 3]| -> f64 {
            let f: Vec<f64> = (0..3).map(|a| (p[a] - origin[a]) / h).collect();
            let mut s = 0.0;
            for c in 0..8 {
                let idx: Vec<i64> = (0..3).map(|a| f[a].floor() as i64 + ((c >> a) & 1)).collect();
                if idx.iter().all(|&i| (0..n as i64).contains(&i)) {
                    let w: f64 = (0..3).map(|a| 1.0 - (f[a] - idx[a] as f64).abs()).product();
                    s += w * blob([idx[0] as usize, idx[1] as usize, idx[2] as usize]) as f64;
                }
            }
            s
        };
        // The pixel centres lie in the plane through the box centre, so the
        // blob's support is within its half diagonal (plus h) of it.
        let reach = (n as f64 + 1.0) * h * 3f64.sqrt() / 2.0 + h;
        let ds = h / 16.0;
        let steps = (2.0 * reach / ds).ceil() as usize;
        let d = cam.direction.as_dvec3();
        let (mut worst, mut peak) = (0.0f64, 0.0f64);
        for row in 0..16 {
            for x in 0..16 {
                let o = cam.pixel_centre(x, row).as_dvec3();
                let tau: f64 = (0..steps)
                    .map(|i| sigma((o + d * (-reach + (i as f64 + 0.5) * ds)).to_array()) * ds)
                    .sum();
                peak = peak.max(tau);
                worst = worst.max((frame.tau[x + 16 * row] as f64 - tau).abs());
            }
        }
        println!("oblique blob: tau error {:.2e} of the peak {peak:.3}", worst / peak);
        assert!(peak > 1.0, "the blob is in view");
        assert!(worst < 1e-3 * peak, "{} of the peak", worst / peak);
    }
}
