//! A scene's previews from its `[camera]`, `[render]` and
//! `[[output.preview]]`: the spectra of every cloud once, then each frame,
//! written as PNG or EXR. The render stage of `cumulus run` and the
//! `cumulus render` command both go through here.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use glam::Vec3;
use serde::Serialize;

use super::camera::{self, Camera};
use super::cloud::Cloud;
use super::fourier::{self, Depth, Prepared};
use super::picture::{self, Difference};
use super::ray_march;
use super::spectrum::Plans;
use crate::scene::{DepthCue, PreviewOutput, Renderer, Scene};

/// The Fourier settings a scene asks for.
pub fn settings(scene: &Scene) -> fourier::Settings {
    let r = &scene.render;
    fourier::Settings {
        interpolation: r.interpolation,
        padding: r.padding,
        premultiply: r.premultiply,
        depth: match r.depth {
            DepthCue::Psi => Depth::Psi,
            DepthCue::Linear => Depth::Linear { strength: r.cue_strength as f32 },
            DepthCue::None => Depth::None,
        },
        threshold: scene.lighting.threshold as f32,
        chords: Default::default(),
        per_cloud: r.per_cloud,
        slabs: r.slabs,
        precision: r.spectra,
        slab_axis: super::pieces::axis_nearest(Vec3::from_array(scene.camera.direction.map(|c| c as f32))),
    }
}

/// The scene's camera, framing `boxes` when `camera.width` is 0.
pub fn scene_camera(scene: &Scene, boxes: &[(Vec3, Vec3)]) -> Camera {
    let c = &scene.camera;
    let v = |a: [f64; 3]| Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32);
    let centre = c.centre.map(v);
    let mut cam =
        Camera::framing(v(c.direction), v(c.up), boxes, centre, c.image[0], c.image[1], c.width as f32, 0.05);
    cam.background = c.background.map(|x| x as f32);
    cam
}

#[derive(Clone, Debug, Serialize)]
pub struct SpectraReport {
    pub cloud: String,
    pub dims: [usize; 3],
    /// The padded box the spectra cover.
    pub box_size: [usize; 3],
    /// Volumes transformed: σt and one per light component and SH coefficient.
    pub volumes: usize,
    pub bytes: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct RenderReport {
    pub settings: fourier::Settings,
    /// Axes an orbit's frames looked along other than the scene camera's,
    /// whose slabs were cut for them, and the seconds that took.
    pub recut_axes: Vec<usize>,
    pub recut_seconds: f64,
    pub spectra: Vec<SpectraReport>,
    /// Building (or loading) all spectra.
    pub spectra_seconds: f64,
    pub image: [usize; 2],
    pub frames: usize,
    /// The first Fourier frame (it also plans the FFTs) and the median of
    /// all of them.
    pub first_frame_seconds: f64,
    pub median_frame_seconds: f64,
    /// Ray-marched frames, when asked for.
    pub reference_median_frame_seconds: Option<f64>,
    /// The first frame against the ray-marched reference (exact transmittance).
    pub reference_difference: Option<Difference>,
    /// The first frame's cloud against the sky behind it.
    pub brightness: Option<picture::Brightness>,
    pub outputs: Vec<PathBuf>,
    /// The process's peak resident memory so far (Linux's VmHWM), bytes.
    pub peak_memory: Option<u64>,
    /// A sun orbit's relighting, seconds per frame (empty when the light
    /// stays as it was read).
    pub relight_seconds: Vec<f64>,
}

/// The process's peak resident memory (VmHWM in /proc/self/status), where
/// the system reports it.
fn peak_memory() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    Some(line.split_whitespace().nth(1)?.parse::<u64>().ok()? * 1024)
}

impl RenderReport {
    pub fn to_text(&self) -> String {
        let mut s = String::new();
        // One line per file; its pieces (connected clouds and slabs) summed.
        let mut names: Vec<&str> = self.spectra.iter().map(|c| c.cloud.as_str()).collect();
        names.dedup();
        for name in names {
            let pieces: Vec<&SpectraReport> = self.spectra.iter().filter(|c| c.cloud == name).collect();
            let bytes: usize = pieces.iter().map(|c| c.bytes).sum();
            let mib = bytes as f64 / (1 << 20) as f64;
            if let [c] = pieces[..] {
                let ([x, y, z], [bx, by, bz]) = (c.dims, c.box_size);
                s += &format!(
                    "spectra {name}: {x}x{y}x{z} in a {bx}x{by}x{bz} box, {} volumes, {mib:.1} MiB\n",
                    c.volumes
                );
            } else {
                let voxels: usize = pieces.iter().map(|c| c.dims.iter().product::<usize>()).sum();
                s += &format!(
                    "spectra {name}: {} pieces (connected clouds x slabs) of {voxels} voxels in all, {} volumes each, {mib:.1} MiB\n",
                    pieces.len(),
                    pieces[0].volumes
                );
            }
        }
        if !self.relight_seconds.is_empty() {
            s += &format!(
                "sun orbit: relit {} frame(s) from the density: first {:.3} s, median {:.3} s per frame\n",
                self.relight_seconds.len(),
                self.relight_seconds[0],
                median(self.relight_seconds.clone())
            );
        }
        s += &format!(
            "spectra {:.3} s; {} frame(s) of {}x{}: first {:.2} ms, median {:.2} ms ({} interpolation, padding {}{}{}, {} precision)\n",
            self.spectra_seconds,
            self.frames,
            self.image[0],
            self.image[1],
            self.first_frame_seconds * 1e3,
            self.median_frame_seconds * 1e3,
            self.settings.interpolation.name(),
            self.settings.padding,
            if self.settings.slabs > 1 {
                format!(" ({} across slabs)", (self.settings.padding as f32).min(fourier::PADDING_ACROSS_SLABS))
            } else {
                String::new()
            },
            if self.settings.premultiply { ", premultiplied" } else { "" },
            match self.settings.precision {
                crate::scene::Precision::Half => "half",
                crate::scene::Precision::Full => "full",
            }
        );
        let spectra_mib = self.spectra.iter().map(|c| c.bytes).sum::<usize>() as f64 / (1 << 20) as f64;
        if let Some(peak) = self.peak_memory {
            s += &format!(
                "memory: spectra {spectra_mib:.1} MiB, peak of the process {:.1} MiB\n",
                peak as f64 / (1 << 20) as f64
            );
        }
        if !self.recut_axes.is_empty() {
            let names: Vec<&str> = self.recut_axes.iter().map(|&a| ["x", "y", "z"][a.min(2)]).collect();
            s += &format!(
                "orbit: slabs also cut across {} for the frames looking along it ({:.3} s)\n",
                names.join(" and "),
                self.recut_seconds
            );
        }
        if let Some(t) = self.reference_median_frame_seconds {
            s += &format!("ray-marched reference: median {:.1} ms per frame\n", t * 1e3);
        }
        if let Some(b) = &self.brightness {
            s += &format!(
                "cloud (tau > {}): median radiance {:.4}, {:.2}x the sky behind it ({:.4}); base {:.4}, tops {:.4}\n",
                picture::CLOUD_DEPTH,
                b.median,
                b.over_background,
                b.background,
                b.base_median,
                b.top_median
            );
        }
        if let Some(d) = &self.reference_difference {
            s += &format!(
                "against the reference: RMSE {:.4}, relative RMSE {:.4}, max |difference| {:.4}, mean on the cloud {:+.1}%\n",
                d.rmse, d.relative_rmse, d.max_abs, 100.0 * d.mean_on_cloud
            );
        }
        s
    }
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        0.0
    } else {
        v[v.len() / 2]
    }
}

/// Spectra for `clouds`, timed.
pub fn prepare_all(clouds: &[Cloud], settings: &fourier::Settings) -> Result<(Vec<Prepared>, f64)> {
    fourier::check(settings)?;
    let start = Instant::now();
    let prepared = clouds
        .iter()
        .map(|c| fourier::prepare(c, settings).with_context(|| format!("spectra of cloud '{}'", c.name)))
        .collect::<Result<Vec<_>>>()?
        .into_iter()
        .flatten()
        .collect();
    Ok((prepared, start.elapsed().as_secs_f64()))
}

/// Renders every preview output: Fourier frames from `prepared` (or
/// ray-marched ones from `clouds`), an orbit when `frames > 1`.
pub fn write_previews(
    scene: &Scene,
    clouds: &[Cloud],
    prepared: &[Prepared],
    spectra_seconds: f64,
    outputs: &[PreviewOutput],
    compare_reference: bool,
) -> Result<RenderReport> {
    let boxes: Vec<(Vec3, Vec3)> = if clouds.is_empty() {
        prepared.iter().map(|p| p.bounds).collect()
    } else {
        clouds.iter().map(Cloud::bounds).collect()
    };
    let start_cam = scene_camera(scene, &boxes);
    let plans = Plans::default();
    let exposure = scene.render.exposure as f32;
    // Slabs are cut across the axis nearest the scene camera's view. An
    // orbit that turns to look along another axis would see them edge on
    // (a slab's ψ then spans its thickness, not the depth the view crosses),
    // so it gets spectra cut across that axis, built from the clouds the
    // first time a frame needs them (saved spectra keep their own cut).
    let render_settings = settings(scene);
    let mut recut: [Option<Vec<Prepared>>; 3] = Default::default();
    let mut recut_seconds = 0.0;
    let (mut times, mut ref_times, mut written) = (Vec::new(), Vec::new(), Vec::new());
    let mut brightness = None;
    let mut difference = None;
    for out in outputs {
        let path = scene.resolve(&out.path);
        for i in 0..out.frames {
            let cam = camera::orbit(&start_cam, i, out.frames);
            let frame = match out.renderer {
                Renderer::Fourier => {
                    let axis = super::pieces::axis_nearest(cam.direction);
                    let pieces = if render_settings.slabs > 1
                        && axis != render_settings.slab_axis
                        && !clouds.is_empty()
                    {
                        if recut[axis].is_none() {
                            let s = fourier::Settings { slab_axis: axis, ..render_settings };
                            let (p, seconds) = prepare_all(clouds, &s)?;
                            recut[axis] = Some(p);
                            recut_seconds += seconds;
                        }
                        recut[axis].as_deref().expect("just built")
                    } else {
                        prepared
                    };
                    let t = Instant::now();
                    let f = fourier::render(pieces, &cam, &plans);
                    times.push(t.elapsed().as_secs_f64());
                    f
                }
                Renderer::Reference => {
                    if clouds.is_empty() {
                        bail!(
                            "{}: the reference renderer needs the lit .vdb, not saved spectra",
                            path.display()
                        );
                    }
                    let t = Instant::now();
                    let f = ray_march::render(clouds, &cam, &ray_march::Settings::default());
                    ref_times.push(t.elapsed().as_secs_f64());
                    f
                }
            };
            if written.is_empty() {
                brightness = picture::brightness(&frame, start_cam.background);
            }
            let target = if out.frames > 1 { picture::numbered(&path, i, out.frames) } else { path.clone() };
            picture::write(&target, &frame, exposure)?;
            written.push(target);
        }
    }
    if let (true, Some(out)) = (compare_reference && !clouds.is_empty(), outputs.first()) {
        // The first frame again, ray-marched, written beside it.
        let t = Instant::now();
        let want = ray_march::render(clouds, &start_cam, &ray_march::Settings::default());
        ref_times.push(t.elapsed().as_secs_f64());
        let got = fourier::render(prepared, &start_cam, &plans);
        difference = Some(picture::difference(&got, &want)?);
        let path = scene.resolve(&out.path);
        let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        let ext = path.extension().map(|e| e.to_string_lossy().into_owned()).unwrap_or_default();
        let target = path.with_file_name(format!("{stem}_reference.{ext}"));
        picture::write(&target, &want, exposure)?;
        written.push(target);
    }
    let first = times.first().copied().unwrap_or(0.0);
    Ok(RenderReport {
        settings: render_settings,
        recut_axes: (0..3).filter(|&a| recut[a].is_some()).collect(),
        recut_seconds,
        spectra: prepared
            .iter()
            .map(|p| SpectraReport {
                cloud: p.name.clone(),
                dims: p.spectra.dims,
                box_size: p.spectra.n,
                volumes: p.spectra.count,
                bytes: p.spectra.bytes(),
            })
            .collect(),
        spectra_seconds,
        image: [start_cam.width, start_cam.height],
        frames: times.len(),
        first_frame_seconds: first,
        median_frame_seconds: median(times),
        reference_median_frame_seconds: (!ref_times.is_empty()).then(|| median(ref_times)),
        reference_difference: difference,
        brightness,
        outputs: written,
        peak_memory: peak_memory(),
        relight_seconds: Vec::new(),
    })
}
