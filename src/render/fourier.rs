//! The Fourier renderer (section 6.2): spectra once per cloud, then per
//! frame one slice of all of them, SH-weighted in frequency space (eq 29),
//! and two inverse 2D FFTs — `red + i·green` and `blue + i·τ` — whatever the
//! number of SH coefficients and light components (docs/conventions.md,
//! Fourier preview).
//!
//! Per cloud, volume 0 is σt (the optical-depth image, so the background is
//! attenuated by exactly `exp(−τ)`, eq 22–23) and volume `1 + c·K + k` is
//! `α·c_{c,k}` for light component c and coefficient k, with α the
//! scattering coefficient `albedo·σt` times the depth substitute (eq 25):
//!
//! - [`Depth::Psi`]: the paper's ψ(η), here the mean transmittance across a
//!   layer of the mean chord ([`super::cloud::psi`]) of the connected cloud
//!   the voxel belongs to ([`Cloud::chord_field`]): a lattice holding several
//!   clouds gives each its own depth;
//! - [`Depth::Linear`]: Totsuka & Levoy's linear depth cue, 1 at the front of
//!   the cloud's bounding sphere falling to `1 − strength` at its back,
//!   applied per frame in frequency space;
//! - [`Depth::None`]: pure X-ray emission.
//!
//! None of these is occlusion: the method sums along each ray. Occlusion
//! comes from cutting: each piece of [`super::pieces`] (a connected cloud,
//! or a slab of one) is rendered into an image of its own footprint, and
//! every pixel composites its pieces along its ray, so nearer clouds, and
//! the near side of a cloud, hide what lies behind them.

use anyhow::{ensure, Result};
use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::camera::Camera;
use super::cloud::{psi, ChordScope, Cloud};
use super::picture::Frame;
use super::pieces::{piece_boxes, Cut};
use super::spectrum::{padded_size, smooth_size, LinearCue, Plans, Spectra, View};
use crate::light::delta_m::Truncation;
use crate::scene::{Interpolation, Precision};

/// What stands in for the transmittance to the eye inside a cloud.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Depth {
    Psi,
    Linear { strength: f32 },
    None,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Settings {
    pub interpolation: Interpolation,
    /// Zero padding of the spectra (1 or 2).
    pub padding: usize,
    /// Divide the volumes by the interpolation kernel's roll-off.
    pub premultiply: bool,
    pub depth: Depth,
    /// σt above which a voxel counts as cloud (for ψ's mean chord).
    pub threshold: f32,
    /// One chord per connected cloud, or one for the lattice.
    pub chords: ChordScope,
    /// Each connected cloud its own spectra, composited in depth order
    /// ([`super::pieces`]).
    pub per_cloud: bool,
    /// Slabs per cloud across `slab_axis` (1: the paper's method).
    pub slabs: usize,
    pub slab_axis: usize,
    /// Storage of the spectra.
    pub precision: Precision,
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            interpolation: Interpolation::Tricubic,
            padding: 2,
            premultiply: false,
            depth: Depth::Psi,
            threshold: 1e-4,
            chords: ChordScope::Component,
            per_cloud: false,
            slabs: 1,
            slab_axis: 0,
            precision: Precision::Full,
        }
    }
}

/// A cloud ready to render: its spectra and what a frame needs besides.
pub struct Prepared {
    pub name: String,
    pub spectra: Spectra,
    /// World position of the spectra's rotation centre (voxel dims/2).
    pub centre: Vec3,
    /// Radius of the sphere around `centre` that holds the lattice.
    pub radius: f32,
    /// World box of the lattice (min, max corners).
    pub bounds: (Vec3, Vec3),
    pub bands: usize,
    /// The cloud's albedo and g, and their δ-M scaling (the phase weights).
    pub truncation: Truncation,
    /// Colour of each light component, in volume order.
    pub colors: Vec<[f32; 3]>,
    /// The unscattered sun (direction, colour), the last volume.
    pub sun: Option<(Vec3, [f32; 3])>,
    pub depth: Depth,
    pub interpolation: Interpolation,
    /// The mean chord ψ assumed (world units): the clouds' chords weighted
    /// by their volume (the one cloud's chord when there is one).
    pub chord: f32,
    /// How many connected clouds ψ told apart, and their shortest and
    /// longest chord.
    pub clouds: usize,
    pub chord_range: (f32, f32),
    /// Per channel, the most in-scattered radiance the cloud can send out
    /// (see [`radiance_bound`]): frames are clamped to it.
    pub radiance_bound: [f32; 3],
}

/// Zero padding of a slab's spectra across the slab axis (along it, the
/// scene's `padding`). The copies of the volume that padding pushes away
/// are seen through the slice; along the slab axis, the axis nearest the
/// view, they fall onto the slab's own footprint, but across it they fall
/// beside it, where the footprint mask drops them, so less padding does:
/// on the default cloudscape, 1.5 across against 2 changed the preview's
/// relative RMSE against its ray-marched reference from 0.0765 to 0.0764
/// (view along +y) and 0.101 to 0.099 (oblique), with 56% of the memory;
/// 1 across showed faint ghosts in the oblique view (docs/conventions.md,
/// Fourier preview).
pub const PADDING_ACROSS_SLABS: f32 = 1.5;

/// Voxels of zero padding across slabs at least (at most the scene's
/// `padding`): a small box padded by half its size has too coarse a
/// spectrum for the slice's taps (a one-voxel cloud's optical depth fell
/// from above 46 to 39 with 1.5 × 3 voxels), and padding it costs nothing.
const MARGIN_ACROSS_SLABS: usize = 8;

/// How far, in voxels, a piece's field reaches past its box (`bounds`, the
/// voxel centres ± h/2): trilinear between centres, it is zero only from
/// the centres ± h on.
const SUPPORT_SPILL: f32 = 0.5;

/// Optical depth per voxel the σt volume is capped at. Past it the
/// background behind the voxel is black anyway (e^{−64} ≈ 1e−28), and
/// the cap keeps τ comparable to the light sharing its inverse FFT
/// (`blue + i·τ`): at σt·h of 1e30, f32 round-off of τ alone swamped blue.
pub const MAX_VOXEL_TAU: f32 = 64.0;

/// The most in-scattered radiance the cloud can send towards any eye, per
/// channel: `albedo·max_x J(x, ·)`. In the model the renderers share, light
/// leaving the cloud along a ray is `∫ T·σs·J ds ≤ albedo·max J·(1 − T)`:
/// however dense the cloud, it cannot exceed this. The Fourier preview has
/// no occlusion and can (X-ray sums through dense voxels), so each piece's
/// light is clamped to `B·(1 − e^{−τ})` of its own optical depth τ there:
/// composited along a ray, pieces then send at most `B·(1 − e^{−τ_all})`.
/// J is bounded per voxel over all directions with the addition theorem, `|Σ_m χ_l·Y_lm(d)·c_lm| ≤ |χ_l|·√((2l+1)/4π)·‖c_l‖`
/// (χ_l the drawing's moments, [`crate::light::delta_m::Truncation::moments`]),
/// and the unscattered sun by the HG lobe's peak; the bound is loose, so
/// ordinary clouds stay well under it and are not changed.
pub fn radiance_bound(cloud: &Cloud) -> [f32; 3] {
    let moments = cloud.truncation.moments(cloud.bands);
    let n = cloud.sigma_t.len();
    let mut bound = [0.0f64; 3];
    // The beam's exact lobe at its peak, per unit σs'.
    let (g0, f) = (cloud.truncation.g.abs() as f64, cloud.truncation.fraction as f64);
    let peak = (1.0 + g0) / (4.0 * std::f64::consts::PI * (1.0 - g0) * (1.0 - g0)) / (1.0 - f);
    for x in 0..n {
        if cloud.sigma_t.data()[x] <= 0.0 {
            continue;
        }
        let mut j = [0.0f64; 3];
        for light in &cloud.lights {
            let mut d = 0.0f64;
            for (l, moment) in moments.iter().enumerate() {
                let norm: f64 = (l * l..(l + 1) * (l + 1))
                    .map(|k| (light.coefficients[k].data()[x] as f64).powi(2))
                    .sum();
                d += moment.abs() as f64
                    * ((2 * l + 1) as f64 / (4.0 * std::f64::consts::PI)).sqrt()
                    * norm.sqrt();
            }
            (0..3).for_each(|ch| j[ch] += light.color[ch].max(0.0) as f64 * d);
        }
        if let Some(sun) = &cloud.sun {
            let t = sun.transmittance.data()[x] as f64;
            (0..3).for_each(|ch| j[ch] += sun.color[ch].max(0.0) as f64 * peak * t);
        }
        (0..3).for_each(|ch| bound[ch] = bound[ch].max(j[ch]));
    }
    bound.map(|b| ((cloud.albedo as f64 * b) as f32).min(f32::MAX))
}

/// Builds the spectra of a cloud's pieces (the one-off O(N³ log N) step):
/// one for the cloud, or one per connected cloud and slab
/// ([`super::pieces`]).
pub fn prepare(cloud: &Cloud, settings: &Settings) -> Result<Vec<Prepared>> {
    // Every voxel with any σt stays: the threshold is for the mean chord only.
    let cloud = cloud.cropped(0.0);
    if !settings.per_cloud && settings.slabs <= 1 {
        // The paper's one volume: no copy of the cropped cloud to cut.
        return Ok(vec![prepare_piece(&cloud, settings)?]);
    }
    let cut = Cut {
        per_cloud: settings.per_cloud,
        slabs: settings.slabs,
        axis: settings.slab_axis,
        threshold: settings.threshold,
    };
    // One piece copied at a time: a big cloud is not held twice over.
    piece_boxes(&cloud, &cut)
        .into_iter()
        .map(|(l, h)| prepare_piece(&cloud.crop_box(l, h), settings))
        .collect()
}

/// Per voxel, the optical depth along the slab axis of the run of cloud
/// voxels (σt above the threshold) through it: ψ of it, the mean
/// transmittance across that run, weights every voxel of the run, so a
/// view along the axis sums exactly the light the run sends out,
/// `Σ σ_i·h·ψ(τ) = 1 − e^{−τ}`, however σt varies along it. A voxel at or
/// below the threshold takes its own optical depth (ψ ≈ 1).
/// docs/conventions.md, Fourier preview.
fn run_depths(sigma: &[f32], cloud: &Cloud, settings: &Settings) -> Vec<f32> {
    let dims = cloud.sigma_t.dims();
    let h = cloud.voxel_size();
    let axis = settings.slab_axis.min(2);
    let stride = [1, dims[0], dims[0] * dims[1]];
    let (u, v) = ((axis + 1) % 3, (axis + 2) % 3);
    let mut out: Vec<f32> = sigma.iter().map(|s| s * h).collect();
    let cloudy = |s: f32| s > settings.threshold;
    for a in 0..dims[u] {
        for b in 0..dims[v] {
            let line = |k: usize| a * stride[u] + b * stride[v] + k * stride[axis];
            let mut k = 0;
            while k < dims[axis] {
                let end = (k..dims[axis]).find(|&e| !cloudy(sigma[line(e)])).unwrap_or(dims[axis]);
                let tau: f32 = (k..end).map(|e| sigma[line(e)] * h).sum();
                (k..end).for_each(|e| out[line(e)] = tau);
                k = end + 1;
            }
        }
    }
    out
}

/// The spectra of one piece.
fn prepare_piece(cloud: &Cloud, settings: &Settings) -> Result<Prepared> {
    let k_count = crate::light::sh::coefficient_count(cloud.bands);
    // σt, the SH volumes, and the unscattered sun's last.
    let count = 1 + cloud.lights.len() * k_count + usize::from(cloud.sun.is_some());
    let mut field = cloud.chord_field(settings.threshold, settings.chords);
    let sigma = cloud.sigma_t.data();
    let tau_cap = MAX_VOXEL_TAU / cloud.voxel_size();
    // The capped σt here too: a voxel past the cap is opaque either way,
    // and σs·c of an uncapped σt can overflow f32 (NaN through the FFT).
    let capped = || sigma.iter().map(|&s| s.min(tau_cap));
    if settings.slabs > 1 {
        // Inside a slab the light to the eye crosses at most the slab (the
        // slabs in front are composited exactly): a thin slab's chord 4V/S
        // is twice its thickness, and would darken it twice over.
        let thickness = cloud.sigma_t.dims()[settings.slab_axis.min(2)] as f32 * cloud.voxel_size();
        field.chords.iter_mut().for_each(|l| *l = l.min(thickness));
        field.components.iter_mut().for_each(|c| c.1 = c.1.min(thickness));
    }
    // ψ's argument per voxel: the optical depth of the layer it stands for,
    // in slabs each voxel's run along the slab axis.
    let depth: Vec<f32> = if settings.slabs > 1 && settings.chords == ChordScope::Component {
        run_depths(&capped().collect::<Vec<_>>(), cloud, settings)
    } else {
        capped().zip(&field.chords).map(|(s, l)| s * l).collect()
    };
    let (chord, shortest, longest) = field.summary(cloud.voxel_size());
    let alpha: Vec<f32> = capped()
        .zip(&depth)
        .map(|(s, &eta)| cloud.albedo * s * if settings.depth == Depth::Psi { psi(eta, 1.0) } else { 1.0 })
        .collect();
    drop(depth);
    let clouds = field.components.len();
    drop(field);
    let premultiply = settings.premultiply.then_some(settings.interpolation);
    let dims = cloud.sigma_t.dims();
    let mut padding = [settings.padding as f32; 3];
    if settings.slabs > 1 {
        for (a, p) in padding.iter_mut().enumerate() {
            if a != settings.slab_axis {
                let at_least = (dims[a] + MARGIN_ACROSS_SLABS) as f32 / dims[a] as f32;
                *p = p.min(PADDING_ACROSS_SLABS.max(at_least));
            }
        }
    }
    let spectra = Spectra::build(
        dims,
        padded_size(dims, padding),
        cloud.voxel_size(),
        count,
        settings.padding,
        premultiply,
        settings.precision,
        |s, out: &mut [f32]| {
            if s == 0 {
                out.iter_mut().zip(sigma).for_each(|(o, s)| *o = s.min(tau_cap));
            } else if s == count - 1 && cloud.sun.is_some() {
                let t = cloud.sun.as_ref().expect("checked").transmittance.data();
                out.iter_mut().zip(t.iter().zip(&alpha)).for_each(|(o, (t, a))| *o = t * a);
            } else {
                let (c, k) = ((s - 1) / k_count, (s - 1) % k_count);
                let coeffs = cloud.lights[c].coefficients[k].data();
                out.iter_mut().zip(coeffs.iter().zip(&alpha)).for_each(|(o, (c, a))| *o = c * a);
            }
        },
    )?;
    let (lo, hi) = cloud.bounds();
    let centre = cloud.centre();
    let radius = (lo - centre).abs().max((hi - centre).abs()).length();
    Ok(Prepared {
        name: cloud.name.clone(),
        spectra,
        centre,
        radius,
        bounds: (lo, hi),
        bands: cloud.bands,
        truncation: cloud.truncation,
        colors: cloud.lights.iter().map(|l| l.color).collect(),
        sun: cloud.sun.as_ref().map(|s| (s.direction, s.color)),
        depth: settings.depth,
        interpolation: settings.interpolation,
        chord,
        clouds,
        chord_range: (shortest, longest),
        radiance_bound: radiance_bound(cloud),
    })
}

/// One cloud's contribution to a frame: in-scattered RGB and τ over a
/// `width × height` window of the frame (inside it) whose top-left pixel is
/// `(x0, row0)`.
struct Patch {
    x0: i64,
    row0: i64,
    width: usize,
    height: usize,
    /// In-scattered red, green, blue and τ.
    cells: Vec<[f32; 4]>,
    /// The piece's world box: pixels order their pieces by where their
    /// rays enter it.
    bounds: (Vec3, Vec3),
}

impl Prepared {
    /// The mix of the slice's volumes into red, green, blue (in-scattered)
    /// and τ for a camera looking along `view` (eq 29's phase weights).
    fn mix(&self, view: Vec3) -> Vec<Vec<f32>> {
        let weights = crate::light::lit_grid::ViewWeights::new(
            self.bands,
            &self.truncation,
            self.sun.map(|(sun, _)| sun),
            view.normalize(),
        );
        let y = &weights.coefficients;
        let count = self.spectra.count;
        let mut mix = vec![vec![0.0f32; count]; 4];
        for (c, color) in self.colors.iter().enumerate() {
            for (k, w) in y.iter().enumerate() {
                for ch in 0..3 {
                    mix[ch][1 + c * y.len() + k] = color[ch] * w;
                }
            }
        }
        if let (Some((_, color)), Some(p)) = (self.sun, weights.beam) {
            for ch in 0..3 {
                mix[ch][count - 1] = color[ch] * p;
            }
        }
        mix[3][0] = 1.0;
        mix
    }

    /// The world box where the piece's field is not zero: trilinear between
    /// voxel centres, it reaches half a voxel past `bounds` on every side.
    fn support(&self) -> (Vec3, Vec3) {
        let spill = Vec3::splat(SUPPORT_SPILL * self.spectra.voxel_size);
        (self.bounds.0 - spill, self.bounds.1 + spill)
    }

    /// The patch's samples along the camera's right and up. The periodic
    /// image must hold the piece's whole footprint, or it wraps: the
    /// projection of its field's support about `centre`, plus a sample each
    /// side. The box, not its bounding sphere: a slab seen face on has a
    /// footprint far narrower than its sphere, and the slice's cost is the
    /// patch's area.
    pub fn patch_size(&self, camera: &Camera) -> [usize; 2] {
        let ps = camera.pixel.max(self.spectra.voxel_size);
        let (lo, hi) = self.support();
        let half = |axis: Vec3| {
            let (a, b) = ((lo - self.centre) * axis, (hi - self.centre) * axis);
            a.abs().max(b.abs()).dot(Vec3::ONE)
        };
        [camera.right, camera.up].map(|axis| smooth_size((2.0 * half(axis) / ps).ceil() as usize + 2))
    }

    fn render(&self, camera: &Camera, plans: &Plans) -> Patch {
        let p = camera.pixel;
        // Never finer than the voxels: zoomed in, the slice would be mostly
        // empty band and its sharp band edge would ring. The patch is
        // rendered at the voxel size and interpolated (bilinearly, as a
        // projection of trilinear voxels would be) into the frame.
        let ps = p.max(self.spectra.voxel_size);
        let [sw, sh] = self.patch_size(camera);
        let rel = self.centre - camera.centre;
        // The cloud's centre in frame pixels (continuous; pixel centres at
        // integers), and its nearest pixel centre.
        let x_cont = rel.dot(camera.right) / p + camera.width as f32 / 2.0 - 0.5;
        let row_cont = camera.height as f32 / 2.0 - 0.5 - rel.dot(camera.up) / p;
        let (xr, rr) = (x_cont.round(), row_cont.round());
        // At frame resolution the shift theorem puts samples exactly on
        // pixel centres; at voxel resolution the samples are interpolated.
        let shift = if ps == p { [(x_cont - xr) * p, (rr - row_cont) * p] } else { [0.0, 0.0] };
        let view = View { u: camera.right, v: camera.up, width: sw, height: sh, pixel: ps, shift };
        // u × v points at the eye: s = +R is the sphere's front.
        let cue = match self.depth {
            Depth::Linear { strength } => Some(LinearCue {
                front: 1.0 - strength / 2.0,
                slope: strength / (2.0 * self.radius),
                first: 1,
            }),
            _ => None,
        };
        let proj = self.spectra.project(&view, &self.mix(camera.direction), self.interpolation, cue, plans);
        // The four images interleaved: one bilinear lookup reads all four.
        let images: Vec<[f32; 4]> = (0..sw * sh).map(|i| [0, 1, 2, 3].map(|o| proj.images[o][i])).collect();
        let lookup = |fj: f32, fb: f32| -> [f32; 4] {
            let (j0, b0) = (fj.floor(), fb.floor());
            let (tj, tb) = (fj - j0, fb - b0);
            let mut out = [0.0f32; 4];
            for (dj, db, w) in [
                (0, 0, (1.0 - tj) * (1.0 - tb)),
                (1, 0, tj * (1.0 - tb)),
                (0, 1, (1.0 - tj) * tb),
                (1, 1, tj * tb),
            ] {
                let (j, b) = (j0 as i64 + dj, b0 as i64 + db);
                if j >= 0 && b >= 0 && (j as usize) < sw && (b as usize) < sh {
                    let v = images[j as usize + sw * b as usize];
                    (0..4).for_each(|o| out[o] += w * v[o]);
                }
            }
            out
        };
        // The footprint: the pixels whose ray crosses the support of the
        // piece's field (the spectra hold a periodic volume: outside its
        // own footprint, a slice shows its neighbouring copies). The field
        // is trilinear between voxel centres, so its support is the box of
        // the centres ± h, half a voxel wider than `bounds` each side: a
        // mask at `bounds` would drop the half voxel of light and optical
        // depth that spills over each cut between two slabs, a dark seam
        // wherever a cut is seen edge on. The box projects to a convex
        // polygon, so each row's pixels are one run, between the outermost
        // crossings of the row with the box's 12 projected edges.
        let (lo, hi) = self.support();
        let corner = |c: usize| {
            let q = Vec3::new(
                if c & 1 == 0 { lo.x } else { hi.x },
                if c & 2 == 0 { lo.y } else { hi.y },
                if c & 4 == 0 { lo.z } else { hi.z },
            ) - camera.centre;
            // (x, row) in frame pixels, pixel centres at integers.
            (
                q.dot(camera.right) / p + camera.width as f32 / 2.0 - 0.5,
                camera.height as f32 / 2.0 - 0.5 - q.dot(camera.up) / p,
            )
        };
        let corners: Vec<(f32, f32)> = (0..8).map(corner).collect();
        let edges: Vec<((f32, f32), (f32, f32))> = (0..8)
            .flat_map(|c| [1, 2, 4].into_iter().filter(move |bit| c & bit == 0).map(move |bit| (c, c | bit)))
            .map(|(a, b)| (corners[a], corners[b]))
            .collect();
        let row_span = |row: f32| -> Option<(i64, i64)> {
            let (mut x_min, mut x_max) = (f32::MAX, f32::MIN);
            for &((xa, ya), (xb, yb)) in &edges {
                if (ya - row) * (yb - row) <= 0.0 && ya != yb {
                    let x = xa + (row - ya) / (yb - ya) * (xb - xa);
                    x_min = x_min.min(x);
                    x_max = x_max.max(x);
                }
            }
            let (a, b) = (x_min.ceil().max(0.0), x_max.floor().min(camera.width as f32 - 1.0));
            (a <= b).then_some((a as i64, b as i64))
        };
        let row_lo = corners.iter().map(|c| c.1).fold(f32::MAX, f32::min).ceil().max(0.0) as i64;
        let row_hi =
            corners.iter().map(|c| c.1).fold(f32::MIN, f32::max).floor().min(camera.height as f32 - 1.0)
                as i64;
        let spans: Vec<Option<(i64, i64)>> = (row_lo..=row_hi).map(|r| row_span(r as f32)).collect();
        let x0 = spans.iter().flatten().map(|s| s.0).min().unwrap_or(0);
        let x1 = spans.iter().flatten().map(|s| s.1).max().unwrap_or(-1);
        let (width, height) = ((x1 - x0 + 1).max(0) as usize, if x1 < x0 { 0 } else { spans.len() });
        let row0 = row_lo;
        let mut cells = vec![[0.0f32; 4]; width * height];
        cells.par_chunks_mut(width.max(1)).zip(&spans).enumerate().for_each(|(py, (row, span))| {
            let Some((a, b)) = *span else { return };
            let frow = (row0 + py as i64) as f32;
            let up = (camera.height as f32 / 2.0 - 0.5 - frow) * p;
            // Along a row only the offset along `right` changes: the patch
            // row is fixed and its column moves p/ps per pixel.
            let fb = ((camera.centre - self.centre).dot(camera.up) + up + shift[1]) / ps + (sh / 2) as f32;
            let fj0 = ((camera.centre - self.centre).dot(camera.right)
                + shift[0]
                + (0.5 - camera.width as f32 / 2.0) * p)
                / ps
                + (sw / 2) as f32;
            for x in a..=b {
                // Slices ring (SH lobes, truncated spectra): no light or
                // optical depth below zero reaches the frame.
                let mut v = lookup(fj0 + x as f32 * p / ps, fb).map(|v| v.max(0.0));
                // At most what a layer of this optical depth can send,
                // B·(1 − e^{−τ}) (see `radiance_bound`), so that pieces
                // composited along a ray stay within B + the background.
                // τ/(1 + τ) ≤ 1 − e^{−τ}: below it no channel is clamped,
                // and the exponential is not needed (it was 6% of a frame).
                let b = &self.radiance_bound;
                let low = v[3] / (1.0 + v[3]);
                if (0..3).any(|ch| v[ch] > b[ch] * low) {
                    let most = -(-v[3]).exp_m1();
                    (0..3).for_each(|ch| v[ch] = v[ch].min(b[ch] * most));
                }
                row[(x - x0) as usize] = v;
            }
        });
        Patch { x0, row0, width, height, cells, bounds: self.bounds }
    }
}

/// Renders the prepared clouds through `camera`. Each pixel composites the
/// pieces its ray meets, farthest first, each over what lies behind it,
/// `L ← S_i + exp(−τ_i)·L`, starting from the background; a piece's depth
/// along the ray is where the ray enters its box (the pieces' boxes are
/// disjoint, so a ray crosses them one after another, [`super::pieces`]).
pub fn render(clouds: &[Prepared], camera: &Camera, plans: &Plans) -> Frame {
    let patches: Vec<Patch> = clouds.par_iter().map(|c| c.render(camera, plans)).collect();
    let (w, p) = (camera.width, camera.pixel);
    let mut frame = Frame::new(w, camera.height, camera.background);
    let d = camera.direction;
    let inv = Vec3::new(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
    frame.rgb.par_chunks_mut(w).zip(frame.tau.par_chunks_mut(w)).enumerate().for_each(|(row, (rgb, tau))| {
        let covering: Vec<&Patch> =
            patches.iter().filter(|q| (q.row0..q.row0 + q.height as i64).contains(&(row as i64))).collect();
        if covering.is_empty() {
            return;
        }
        let up = (camera.height as f32 / 2.0 - 0.5 - row as f32) * p;
        let mut hits: Vec<(f32, [f32; 4])> = Vec::with_capacity(covering.len());
        for x in 0..w {
            hits.clear();
            let origin =
                camera.centre + camera.right * ((x as f32 + 0.5 - w as f32 / 2.0) * p) + camera.up * up;
            for q in &covering {
                let col = x as i64 - q.x0;
                if col < 0 || col >= q.width as i64 {
                    continue;
                }
                let c = q.cells[q.width * (row - q.row0 as usize) + col as usize];
                if c[3] == 0.0 && c[0] == 0.0 && c[1] == 0.0 && c[2] == 0.0 {
                    continue;
                }
                hits.push((entry(q.bounds, origin, inv), c));
            }
            // Farthest first; ties (a ray that grazes) in the pieces' order.
            hits.sort_by(|a, b| b.0.total_cmp(&a.0));
            for (_, c) in &hits {
                let t = (-c[3]).exp();
                for ch in 0..3 {
                    rgb[x][ch] = c[ch] + t * rgb[x][ch];
                }
                tau[x] += c[3];
            }
        }
    });
    frame
}

/// Where the ray `origin + t·d` (`inv` = 1/d per axis) enters the box:
/// the largest of the slabs' near crossings (a ray that misses the box, as
/// a pixel its interpolated footprint reaches may, gets the same formula's
/// value, which still orders it by its nearest point).
fn entry((lo, hi): (Vec3, Vec3), origin: Vec3, inv: Vec3) -> f32 {
    let mut t = f32::NEG_INFINITY;
    for a in 0..3 {
        if inv[a].is_finite() {
            let (t0, t1) = ((lo[a] - origin[a]) * inv[a], (hi[a] - origin[a]) * inv[a]);
            t = t.max(t0.min(t1));
        }
    }
    t
}

/// Checks settings that come from the command line or a scene.
pub fn check(settings: &Settings) -> Result<()> {
    ensure!((1..=2).contains(&settings.padding), "padding must be 1 or 2, got {}", settings.padding);
    if let Depth::Linear { strength } = settings.depth {
        ensure!((0.0..=1.0).contains(&strength), "depth cue strength must be within 0..=1, got {strength}");
    }
    Ok(())
}
