//! The paper's fast mode (eq 12–19): one sweep of slices away from the sun.
//!
//! Per voxel the incident light is sampled in N directions (a Fibonacci
//! set) and projected to SH with weights 4π/N (eq 19):
//! - **direct sun** (eq 12–15): the sun's beam, `T_sun·δ(ω − sun)`, kept
//!   exact: its transmittance is marched as optical depth and its
//!   projection is `T_sun·Y(sun)`. (The paper weights the sun sample by 4π/N
//!   like the others, which would make the sun's energy depend on N.)
//! - **forward light** (eq 16–18) for the sample directions within 78° of
//!   the sweep axis towards the sun: their upstream point lies in the slice
//!   just computed, so each sample carries the upstream sample, attenuated,
//!   plus the light the upstream voxel scatters into it, `albedo·(1 − T)·J`,
//!   where J is the phase-weighted incident light (the sun's single scatter
//!   from the exact lobe, normalised over the sample directions
//!   ([`sh::sun_lobe`]), the rest from the upstream voxel's SH coefficients).
//! - **backward light**, the paper's constant ξ, for the other directions:
//!   what the background would give through the cloud behind the voxel,
//!   plus what that cloud reflects back: the cloud behind is taken as a
//!   homogeneous slab of the optical depth τ_b behind the voxel along the
//!   sweep axis, whose two-stream reflectance ([`TwoStream`]) returns the
//!   forward samples' irradiance and the sun's beam as isotropic radiance
//!   over the backward samples. The forward samples re-scatter it
//!   downstream, so back-scatter reaches the lit side and the sweep's J
//!   holds multiple scattering (docs/conventions.md, "Fast lighting's
//!   back-scatter"). In clear air with no cloud behind it is exactly the
//!   background.
//!
//! One sweep: what the slab closure misses (light that leaves the cloud
//! behind sideways, horizon light entering from the side) the converged
//! mode measures (docs/lighting.md).
//!
//! Two kernels march the same sweep ([`Sweep`], set up here once):
//! - [`sparse`], the one cumulus runs: it marches only where light differs
//!   from the background, and projects and convolves only the voxels with
//!   medium and those their J is borrowed from (docs/lighting.md,
//!   "Sparse sweeps");
//! - [`dense`], every voxel for every direction: the reference the sparse
//!   kernel is tested against (the same arithmetic, so the same values
//!   within f32 rounding).

pub mod dense;
pub mod sparse;

use glam::Vec3;
use rayon::prelude::*;

use super::model::{Component, Environment, Medium};
use super::sh::{self, Quadrature};
use super::sweep::{optical_depth, sun_optical_depth, March, SliceShape};
use super::two_stream::TwoStream;
use super::{Effects, Lit};

/// Sun, sky zenith and sky horizon.
pub const MAX_COMPONENTS: usize = 3;

/// Forward samples are those whose cosine with the sweep axis is above this
/// (about 78°: 40% of the sphere). Closer to 90° the step to the upstream
/// slice grows as 1/cos; 0.2 keeps it within 5 cells.
const FORWARD_COS: f32 = 0.2;

/// What the backward samples hold besides the background seen through the
/// cloud behind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backward {
    /// The cloud behind's two-stream reflection: the fast mode.
    Reflected,
    /// Nothing more: the sweep's light is then a partial sum of scattering
    /// orders, from below, the converged mode's start. (From the reflected
    /// start, which can lie above the solution, the converged mode's
    /// change-based error estimate came out 23% below the true error in
    /// tests/fast/light_converged.rs.)
    Background,
}

/// One forward sample direction: its march, its basis weighted for
/// projection, the phase-convolved basis (J from SH coefficients), and per
/// component the sun's single-scatter phase, the background radiance and
/// the diffuse J of clear air (the background light, phase weighted: what
/// lies upstream of the grid's boundary).
pub struct Sample {
    pub march: March,
    pub proj: Vec<f32>,
    pub conv: Vec<f32>,
    /// Quadrature weight × cosine with the sweep axis (its irradiance share).
    pub axis_weight: f32,
    /// J of a unit radiance over the backward samples.
    pub back_conv: f32,
    pub sun_phase: [f32; MAX_COMPONENTS],
    pub background: [f32; MAX_COMPONENTS],
    pub clear_j: [f32; MAX_COMPONENTS],
}

/// Everything both kernels share: the sweep's axis and slices, its forward
/// samples, the backward samples' projections, and the optical depths to
/// the sun and behind each voxel.
/// What lies behind a voxel ([`Sweep::behind`]).
pub struct Behind {
    pub transmittance: f32,
    pub reflectance: [f32; 2],
}

/// Calls `$f::<K>(args)` with `K` the coefficient count `$k` of 1–8 SH
/// bands, so the kernels' loops over coefficients have a fixed length.
macro_rules! with_coefficient_count {
    ($k:expr, $f:ident($($arg:expr),*)) => {
        match $k {
            1 => $f::<1>($($arg),*),
            4 => $f::<4>($($arg),*),
            9 => $f::<9>($($arg),*),
            16 => $f::<16>($($arg),*),
            25 => $f::<25>($($arg),*),
            36 => $f::<36>($($arg),*),
            49 => $f::<49>($($arg),*),
            64 => $f::<64>($($arg),*),
            k => unreachable!("{k} is no SH coefficient count"),
        }
    };
}
pub(crate) use with_coefficient_count;

pub struct Sweep<'a> {
    pub medium: &'a Medium<'a>,
    pub nc: usize,
    pub k_count: usize,
    pub sun_lit: Vec<bool>,
    pub forward_scattering: bool,
    /// The backward samples hold the cloud behind's reflection.
    pub reflect: bool,
    pub tau_sun: Vec<f32>,
    /// Optical depth behind each voxel, along the sweep axis away from the sun.
    pub tau_back: Vec<f32>,
    pub sun_axis_cos: f32,
    pub behind_slab: TwoStream,
    /// Slices along the sun's dominant axis, upstream first.
    pub march: March,
    /// Slices padded for every forward sample's taps.
    pub shape: SliceShape,
    pub samples: Vec<Sample>,
    /// Per component, the projection of its background over the backward samples.
    pub back_bg: Vec<Vec<f32>>,
    /// The projection of a unit radiance over the backward samples.
    pub back_one: Vec<f32>,
}

impl<'a> Sweep<'a> {
    pub fn new(
        backward: Backward,
        medium: &'a Medium<'a>,
        env: &Environment,
        components: &[Component],
        effects: &Effects,
        bands: usize,
        dirs: &Quadrature,
    ) -> Sweep<'a> {
        assert!(components.len() <= MAX_COMPONENTS, "at most {MAX_COMPONENTS} light components");
        let nc = components.len();
        let dims = medium.dims;
        let cells = medium.sigma_t.len();
        let k_count = sh::coefficient_count(bands);
        let h = medium.voxel_size;
        let sun_lit: Vec<bool> =
            components.iter().map(|c| *c == Component::Sun && effects.direct_sun).collect();
        let tau_sun =
            if sun_lit.contains(&true) { sun_optical_depth(medium, env.sun) } else { vec![0.0; cells] };

        // The sweep follows the sun's dominant axis whatever the component, so
        // every component sees the same forward/backward split.
        let march = March::new(env.sun, dims, h);
        let mut axis_dir = [0.0f32; 3];
        axis_dir[march.axis] = if env.sun.to_array()[march.axis] > 0.0 { 1.0 } else { -1.0 };
        let axis_dir = Vec3::from(axis_dir);
        let (fwd, bwd): (Vec<usize>, Vec<usize>) =
            (0..dirs.directions.len()).partition(|&j| dirs.directions[j].dot(axis_dir) > FORWARD_COS);
        let tau_back = optical_depth(medium.sigma_t, dims, h, -axis_dir);

        let basis = |w: Vec3| {
            let mut y = vec![0.0f32; k_count];
            sh::eval(bands, w, &mut y);
            y
        };
        let zonal = sh::hg_zonal(medium.g, bands);
        let mut clear = vec![vec![0.0f32; k_count]; nc];
        for (&w, &weight) in dirs.directions.iter().zip(&dirs.weights) {
            let y = basis(w);
            for (c, comp) in components.iter().enumerate() {
                let bg = env.background(*comp, w);
                y.iter().zip(&mut clear[c]).for_each(|(y, v)| *v += weight * bg * y);
            }
        }
        let per_component =
            |f: &dyn Fn(usize) -> f32| std::array::from_fn(|c| if c < nc { f(c) } else { 0.0 });
        // The sun's lobe normalised over the directions ([`sh::sun_lobe`]).
        let lobe = sh::sun_lobe(medium.g, env.sun, dirs);
        let mut samples: Vec<Sample> = fwd
            .iter()
            .map(|&j| {
                let w = dirs.directions[j];
                let y = basis(w);
                let mut conv = y.clone();
                sh::convolve(&mut conv, &zonal);
                let sun_phase = lobe[j];
                Sample {
                    march: March::new_along(w, march.axis, dims, h),
                    proj: y.iter().map(|v| v * dirs.weights[j]).collect(),
                    axis_weight: dirs.weights[j] * w.dot(axis_dir),
                    back_conv: 0.0,
                    sun_phase: per_component(&|c| if sun_lit[c] { sun_phase } else { 0.0 }),
                    background: per_component(&|c| env.background(components[c], w)),
                    clear_j: per_component(&|c| clear[c].iter().zip(&conv).map(|(a, b)| a * b).sum()),
                    conv,
                }
            })
            .collect();
        // Backward samples enter only through these projections: of each
        // component's background, and of a constant.
        let mut back_bg = vec![vec![0.0f32; k_count]; nc];
        let mut back_one = vec![0.0f32; k_count];
        for &j in &bwd {
            let (w, y) = (dirs.directions[j], basis(dirs.directions[j]));
            for k in 0..k_count {
                back_one[k] += dirs.weights[j] * y[k];
            }
            for (c, comp) in components.iter().enumerate() {
                let bg = env.background(*comp, w);
                back_bg[c].iter_mut().zip(&y).for_each(|(v, y)| *v += dirs.weights[j] * bg * y);
            }
        }
        for s in &mut samples {
            s.back_conv = s.conv.iter().zip(&back_one).map(|(a, b)| a * b).sum();
        }
        let pad = samples.iter().map(|s| s.march.reach()).max().unwrap_or(0);
        let shape = march.shape_with_pad(dims, pad);
        Sweep {
            medium,
            nc,
            k_count,
            sun_lit,
            forward_scattering: effects.forward_scattering,
            reflect: backward == Backward::Reflected && effects.backward_scattering,
            tau_sun,
            tau_back,
            sun_axis_cos: env.sun.dot(axis_dir).max(0.0),
            behind_slab: TwoStream::new(medium.albedo, medium.g),
            march,
            shape,
            samples,
            back_bg,
            back_one,
        }
    }

    /// What lies behind `cell`: its transmittance to the far side, and the
    /// reflectance of the cloud there for diffuse light and for the sun's beam.
    #[inline]
    pub fn behind(&self, cell: usize) -> Behind {
        let t = self.tau_back[cell];
        let reflectance = if self.reflect {
            [
                self.behind_slab.diffuse_reflectance(t) as f32,
                self.behind_slab.beam_reflectance(t, self.sun_axis_cos) as f32,
            ]
        } else {
            [0.0; 2]
        };
        Behind { transmittance: (-t).exp(), reflectance }
    }

    /// The coefficients of one voxel and component from its forward
    /// samples' radiance (`radiance(s)`): their projection, the background
    /// seen through the cloud behind and what that cloud reflects. Returns
    /// the reflected radiance (the isotropic part over the backward samples).
    #[inline(always)]
    pub fn coefficients<const K: usize>(
        &self,
        c: usize,
        behind: &Behind,
        t_sun: f32,
        radiance: impl Fn(usize) -> f32,
        coeff: &mut [f32; K],
    ) -> f32 {
        *coeff = [0.0; K];
        // The forward samples' irradiance on the cloud behind the voxel,
        // which it reflects back as a Lambertian surface would: radiance
        // R·E/π on every backward sample.
        let mut down = 0.0;
        for (i, s) in self.samples.iter().enumerate() {
            let r = radiance(i);
            down += r * s.axis_weight;
            let proj: &[f32; K] = s.proj[..].try_into().expect("K coefficients");
            for k in 0..K {
                coeff[k] += r * proj[k];
            }
        }
        let scatter = if self.reflect && !self.samples.is_empty() {
            let [diffuse, beam] = behind.reflectance;
            let sun = if self.sun_lit[c] { beam * t_sun * self.sun_axis_cos } else { 0.0 };
            (diffuse * down + sun) / std::f32::consts::PI
        } else {
            0.0
        };
        let (back_bg, back_one): (&[f32; K], &[f32; K]) =
            (self.back_bg[c][..].try_into().expect("K"), self.back_one[..].try_into().expect("K"));
        for k in 0..K {
            coeff[k] += behind.transmittance * back_bg[k] + scatter * back_one[k];
        }
        scatter
    }

    /// A forward sample's diffuse J from a voxel's coefficients, less the
    /// reflected radiance of a clear voxel (`clear`).
    #[inline(always)]
    pub fn diffuse_j<const K: usize>(s: &Sample, coeff: &[f32; K], clear: f32) -> f32 {
        let conv: &[f32; K] = s.conv[..].try_into().expect("K");
        let mut d = coeff[0] * conv[0];
        for k in 1..K {
            d += coeff[k] * conv[k];
        }
        d - clear * s.back_conv
    }

    /// The result per component, holding `coeffs` at the medium's voxels.
    fn into_lit(
        self,
        coeffs: Vec<Vec<f32>>,
        voxels: Option<Vec<usize>>,
        env: &Environment,
        bands: usize,
    ) -> Vec<Lit> {
        let tau_sun = match &voxels {
            Some(v) => v.iter().map(|&c| self.tau_sun[c]).collect(),
            None => self.tau_sun,
        };
        coeffs
            .into_iter()
            .zip(&self.sun_lit)
            .map(|(diffuse, &lit)| Lit {
                diffuse,
                tau_sun: tau_sun.clone(),
                bands,
                sun: lit.then_some(env.sun),
                voxels: voxels.clone(),
            })
            .collect()
    }
}

/// Which kernel marches the sweep.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// [`sparse`]: the voxels with medium, from the tiles that reach them.
    Sparse,
    /// [`dense`]: every voxel (the reference).
    Dense,
}

/// Lights every component in one sweep: they share every lookup weight and
/// transmittance, and differ only in their background and sun terms. The
/// sparse kernel's result holds the voxels with medium (σt > 0), the
/// dense one's every voxel.
#[allow(clippy::too_many_arguments)]
pub fn light(
    kernel: Kernel,
    backward: Backward,
    medium: &Medium,
    env: &Environment,
    components: &[Component],
    effects: &Effects,
    bands: usize,
    dirs: &Quadrature,
) -> Vec<Lit> {
    if components.is_empty() {
        // No light source among the effects: nothing to sweep.
        return Vec::new();
    }
    let sweep = Sweep::new(backward, medium, env, components, effects, bands, dirs);
    match kernel {
        Kernel::Sparse => {
            let voxels: Vec<usize> =
                medium.sigma_t.par_iter().enumerate().filter(|(_, s)| **s > 0.0).map(|(c, _)| c).collect();
            let coeffs = sparse::sweep(&sweep, &voxels);
            sweep.into_lit(coeffs, Some(voxels), env, bands)
        }
        Kernel::Dense => {
            let coeffs = dense::sweep(&sweep);
            sweep.into_lit(coeffs, None, env, bands)
        }
    }
}
