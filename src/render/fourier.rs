//! The Fourier renderer (section 6.2): spectra once per cloud, then per
//! frame one slice of all of them, SH-weighted in frequency space (eq 29),
//! and two inverse 2D FFTs — `red + i·green` and `blue + i·τ` — whatever the
//! number of SH coefficients and light components.
//!
//! Per cloud, volume 0 is σt (the optical-depth image, so the background is
//! attenuated by exactly `exp(−τ)`, eq 22–23) and volume `1 + c·K + k` is
//! `α·c_{c,k}` for light component c and coefficient k, with α the
//! scattering coefficient `albedo·σt` times the depth substitute (eq 25):
//!
//! - [`Depth::Psi`]: the paper's ψ(η), here the mean transmittance across a
//!   layer of the cloud's mean chord ([`super::cloud::psi`]);
//! - [`Depth::Linear`]: Totsuka & Levoy's linear depth cue, 1 at the front of
//!   the cloud's bounding sphere falling to `1 − strength` at its back,
//!   applied per frame in frequency space;
//! - [`Depth::None`]: pure X-ray emission.
//!
//! None of these is occlusion: the method sums along each ray. Several
//! clouds are rendered one by one into images of their own footprint and
//! composited nearest first, so nearer clouds do hide farther ones.

use anyhow::{ensure, Result};
use glam::Vec3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::camera::Camera;
use super::cloud::{psi, Cloud};
use super::picture::Frame;
use super::spectrum::{smooth_size, Interpolation, LinearCue, Plans, Spectra, View};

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
}

impl Default for Settings {
    fn default() -> Self {
        Settings {
            interpolation: Interpolation::Tricubic,
            padding: 2,
            premultiply: false,
            depth: Depth::Psi,
            threshold: 1e-4,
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
    pub g: f32,
    /// Colour of each light component, in volume order.
    pub colors: Vec<[f32; 3]>,
    /// The unscattered sun (direction, colour), the last volume.
    pub sun: Option<(Vec3, [f32; 3])>,
    pub depth: Depth,
    pub interpolation: Interpolation,
    /// The mean chord ψ assumed (world units).
    pub chord: f32,
}

/// Builds a cloud's spectra (the one-off O(N³ log N) step).
pub fn prepare(cloud: &Cloud, settings: &Settings) -> Result<Prepared> {
    // Every voxel with any σt stays: the threshold is for the mean chord only.
    let cloud = &cloud.cropped(0.0);
    let k_count = crate::light::sh::coefficient_count(cloud.bands);
    // σt, the SH volumes, and the unscattered sun's last.
    let count = 1 + cloud.lights.len() * k_count + usize::from(cloud.sun.is_some());
    let chord = cloud.mean_chord(settings.threshold);
    let sigma = cloud.sigma_t.data();
    let alpha: Vec<f32> = sigma
        .iter()
        .map(|&s| {
            cloud.albedo * s * if settings.depth == Depth::Psi { psi(s, chord) } else { 1.0 }
        })
        .collect();
    let premultiply = settings.premultiply.then_some(settings.interpolation);
    let spectra = Spectra::build(
        cloud.sigma_t.dims(),
        cloud.voxel_size(),
        count,
        settings.padding,
        premultiply,
        |s, out| {
            if s == 0 {
                out.copy_from_slice(sigma);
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
        g: cloud.g,
        colors: cloud.lights.iter().map(|l| l.color).collect(),
        sun: cloud.sun.as_ref().map(|s| (s.direction, s.color)),
        depth: settings.depth,
        interpolation: settings.interpolation,
        chord,
    })
}

/// One cloud's contribution to a frame: in-scattered RGB and τ over a
/// `width × height` window of the frame whose top-left pixel is `(x0, row0)`.
struct Patch {
    x0: i64,
    row0: i64,
    width: usize,
    height: usize,
    rgb: Vec<[f32; 3]>,
    tau: Vec<f32>,
    depth: f32,
}

impl Prepared {
    /// The mix of the slice's volumes into red, green, blue (in-scattered)
    /// and τ for a camera looking along `view` (eq 29's phase weights).
    fn mix(&self, view: Vec3) -> Vec<Vec<f32>> {
        let y = {
            let mut y = vec![0.0f32; crate::light::sh::coefficient_count(self.bands)];
            crate::light::sh::eval(self.bands, view.normalize(), &mut y);
            crate::light::sh::convolve(&mut y, &crate::light::sh::hg_zonal(self.g, self.bands));
            y
        };
        let count = self.spectra.count;
        let mut mix = vec![vec![0.0f32; count]; 4];
        for (c, color) in self.colors.iter().enumerate() {
            for (k, w) in y.iter().enumerate() {
                for ch in 0..3 {
                    mix[ch][1 + c * y.len() + k] = color[ch] * w;
                }
            }
        }
        if let Some((sun, color)) = self.sun {
            let p = crate::light::model::henyey_greenstein(self.g, sun.dot(view.normalize()));
            for ch in 0..3 {
                mix[ch][count - 1] = color[ch] * p;
            }
        }
        mix[3][0] = 1.0;
        mix
    }

    fn render(&self, camera: &Camera, plans: &Plans) -> Patch {
        let p = camera.pixel;
        // Never finer than the voxels: zoomed in, the slice would be mostly
        // empty band and its sharp band edge would ring. The patch is
        // rendered at the voxel size and interpolated (bilinearly, as a
        // projection of trilinear voxels would be) into the frame.
        let ps = p.max(self.spectra.voxel_size);
        // The periodic image must hold the whole footprint, or it wraps.
        let side = smooth_size((2.0 * self.radius / ps).ceil() as usize + 2);
        let rel = self.centre - camera.centre;
        // The cloud's centre in frame pixels (continuous; pixel centres at
        // integers), and its nearest pixel centre.
        let x_cont = rel.dot(camera.right) / p + camera.width as f32 / 2.0 - 0.5;
        let row_cont = camera.height as f32 / 2.0 - 0.5 - rel.dot(camera.up) / p;
        let (xr, rr) = (x_cont.round(), row_cont.round());
        // At frame resolution the shift theorem puts samples exactly on
        // pixel centres; at voxel resolution the samples are interpolated.
        let shift = if ps == p { [(x_cont - xr) * p, (rr - row_cont) * p] } else { [0.0, 0.0] };
        let view = View { u: camera.right, v: camera.up, width: side, height: side, pixel: ps, shift };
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
        // Patch sample (j, b) (b up) sits at the rotation centre + (j − side/2,
        // b − side/2)·ps − shift.
        let at = |img: &[f32], fj: f32, fb: f32| -> f32 {
            let (j0, b0) = (fj.floor(), fb.floor());
            let (tj, tb) = (fj - j0, fb - b0);
            let v = |j: f32, b: f32| {
                if j < 0.0 || b < 0.0 || j >= side as f32 || b >= side as f32 {
                    0.0
                } else {
                    img[j as usize + side * b as usize]
                }
            };
            let top = v(j0, b0 + 1.0) * (1.0 - tj) + v(j0 + 1.0, b0 + 1.0) * tj;
            let bottom = v(j0, b0) * (1.0 - tj) + v(j0 + 1.0, b0) * tj;
            bottom * (1.0 - tb) + top * tb
        };
        // The footprint in frame pixels: the bounding sphere's square.
        let reach = (self.radius / p).ceil() as i64 + 1;
        let (x0, row0) = (xr as i64 - reach, rr as i64 - reach);
        let size = (2 * reach + 1) as usize;
        let mut rgb = vec![[0.0f32; 3]; size * size];
        let mut t = vec![0.0f32; size * size];
        // The spectra hold a periodic volume: outside the lattice's own
        // footprint, what the slice shows are its neighbouring copies.
        let (lo, hi) = self.bounds;
        for py in 0..size {
            for px in 0..size {
                let (fx, frow) = ((x0 + px as i64) as f32, (row0 + py as i64) as f32);
                let q = camera.centre
                    + camera.right * ((fx + 0.5 - camera.width as f32 / 2.0) * p)
                    + camera.up * ((camera.height as f32 / 2.0 - 0.5 - frow) * p);
                if super::camera::slab(q, camera.direction, lo, hi).is_none() {
                    continue;
                }
                let d = q - self.centre;
                let fj = (d.dot(camera.right) + shift[0]) / ps + (side / 2) as f32;
                let fb = (d.dot(camera.up) + shift[1]) / ps + (side / 2) as f32;
                let i = px + size * py;
                // Slices ring (SH lobes, truncated spectra): no light or
                // optical depth below zero reaches the frame.
                for c in 0..3 {
                    rgb[i][c] = at(&proj.images[c], fj, fb).max(0.0);
                }
                t[i] = at(&proj.images[3], fj, fb).max(0.0);
            }
        }
        Patch { x0, row0, width: size, height: size, rgb, tau: t, depth: rel.dot(camera.direction) }
    }
}

/// Renders the prepared clouds through `camera`: nearest cloud first,
/// `L = Σ_i T_<i·S_i + T_all·background`.
pub fn render(clouds: &[Prepared], camera: &Camera, plans: &Plans) -> Frame {
    let mut patches: Vec<Patch> = clouds.par_iter().map(|c| c.render(camera, plans)).collect();
    patches.sort_by(|a, b| a.depth.total_cmp(&b.depth));
    let (w, h) = (camera.width, camera.height);
    let mut frame = Frame::new(w, h, [0.0; 3]);
    let mut transmittance = vec![1.0f32; w * h];
    for patch in &patches {
        for py in 0..patch.height {
            let row = patch.row0 + py as i64;
            if row < 0 || row >= h as i64 {
                continue;
            }
            for px in 0..patch.width {
                let x = patch.x0 + px as i64;
                if x < 0 || x >= w as i64 {
                    continue;
                }
                let (src, dst) = (px + patch.width * py, x as usize + w * row as usize);
                let t = transmittance[dst];
                for c in 0..3 {
                    frame.rgb[dst][c] += t * patch.rgb[src][c];
                }
                frame.tau[dst] += patch.tau[src];
                transmittance[dst] = t * (-patch.tau[src]).exp();
            }
        }
    }
    for (px, t) in frame.rgb.iter_mut().zip(&transmittance) {
        for c in 0..3 {
            px[c] += t * camera.background[c];
        }
    }
    frame
}

/// Checks settings that come from the command line or a scene.
pub fn check(settings: &Settings) -> Result<()> {
    ensure!((1..=2).contains(&settings.padding), "padding must be 1 or 2, got {}", settings.padding);
    if let Depth::Linear { strength } = settings.depth {
        ensure!((0.0..=1.0).contains(&strength), "depth cue strength must be within 0..=1, got {strength}");
    }
    Ok(())
}
