//! `cumulus compare SCENE`: the preview beside Cycles.
//!
//! Runs the scene (its `.vdb` with SH grids, the scene `.glb` and the
//! preview as linear EXR), then Blender headless twice through the glb —
//! so Cycles sees exactly the preview's camera and sun — once with the
//! baked-lighting material (cumulus's own light: what is left is the
//! Fourier preview's error) and twice path-traced with the physical material
//! and two seeds (what is left is the lighting's error too; the two
//! path-traced renders' difference is Cycles' own noise, the floor no
//! comparison with it can go below). cumulus's ray-marched reference of the
//! same light is rendered too (`ray_marched.exr`): it draws the SH light
//! as cumulus defines it, without Cycles' interpolation. Writes a side-by-side PNG
//! (preview | Cycles baked | Cycles path-traced | difference heat map with
//! its scale bar below) and the metrics as JSON.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::render::picture::{self, Frame};
use crate::scene::{OutputGrid, PreviewOutput, Renderer, ReportOutput, Scene, VdbOutput};

#[derive(Clone, Debug, Serialize)]
pub struct Metrics {
    pub rmse: f64,
    pub relative_rmse: f64,
    /// Mean of |a − b| / b over the cloud's pixels (radiance averaged over
    /// the channels).
    pub mean_relative_error_on_cloud: f64,
    /// Structural similarity of the two pictures as the PNG shows them
    /// (1: identical).
    pub ssim: f64,
}

/// Mean radiance over the cloud's pixels (averaged over the channels).
#[derive(Clone, Debug, Serialize)]
pub struct Means {
    pub preview: f64,
    /// cumulus's ray-marched reference renderer with the baked light.
    pub ray_marched: f64,
    pub baked: f64,
    pub path_traced: f64,
    /// The second path-traced render (another seed).
    pub path_traced_second: f64,
    /// The sky behind the cloud (the camera's background).
    pub background: f64,
}

/// Samples per pixel of the baked render, at most.
pub const BAKED_SAMPLES: usize = 32;

/// How Cycles path-traces.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Cycles {
    /// Samples per pixel.
    pub samples: usize,
    /// Volume bounces: a thick cloud of albedo near 1 scatters light
    /// hundreds of times, and a path cut short is light lost.
    pub bounces: usize,
}

#[derive(Clone, Debug, Serialize)]
pub struct CompareReport {
    pub image: [usize; 2],
    pub cloud_pixels: usize,
    pub cycles: Cycles,
    pub preview_vs_path_traced: Metrics,
    pub preview_vs_baked: Metrics,
    pub baked_vs_path_traced: Metrics,
    /// cumulus's ray-marched reference (exact transmittance, the baked
    /// light) against Cycles path-traced.
    pub ray_marched_vs_path_traced: Metrics,
    /// The two path-traced renders against each other: Cycles' own noise.
    pub path_traced_noise: Metrics,
    pub mean_on_cloud: Means,
    /// Largest |preview − path-traced| (mean over channels): the heat map's
    /// full scale.
    pub heat_map_scale: f64,
    pub seconds: Times,
    pub outputs: Vec<PathBuf>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Times {
    pub pipeline: f64,
    pub preview_frame: f64,
    pub cycles_baked: f64,
    /// Each of the two path-traced renders.
    pub cycles_path_traced: [f64; 2],
}

/// Mean radiance (over the channels) of the pixels `cloud` marks.
pub fn mean_on(frame: &Frame, cloud: &[bool]) -> f64 {
    let (sum, n) = frame
        .rgb
        .iter()
        .zip(cloud)
        .filter(|(_, c)| **c)
        .fold((0.0, 0usize), |(s, n), (p, _)| (s + mean(*p), n + 1));
    sum / n.max(1) as f64
}

fn metrics(a: &Frame, b: &Frame, cloud: &[bool], exposure: f32) -> Result<Metrics> {
    let d = picture::difference(a, b)?;
    let (mut sum, mut n) = (0.0f64, 0usize);
    for (i, inside) in cloud.iter().enumerate() {
        if *inside {
            let (x, y) = (mean(a.rgb[i]), mean(b.rgb[i]));
            if y > 1e-6 {
                sum += ((x - y) / y).abs();
                n += 1;
            }
        }
    }
    Ok(Metrics {
        rmse: d.rmse,
        relative_rmse: d.relative_rmse,
        mean_relative_error_on_cloud: sum / n.max(1) as f64,
        ssim: crate::render::ssim::ssim(a, b, exposure)?,
    })
}

fn mean(p: [f32; 3]) -> f64 {
    (p[0] as f64 + p[1] as f64 + p[2] as f64) / 3.0
}

/// The cloud's pixels: where any of `frames` differs from the background
/// by more than 1% in a channel.
pub fn cloud_pixels(frames: &[&Frame], background: [f32; 3]) -> Vec<bool> {
    let off = |p: [f32; 3]| (0..3).any(|c| (p[c] - background[c]).abs() > 0.01 * background[c].max(0.01));
    (0..frames[0].rgb.len()).map(|i| frames.iter().any(|f| off(f.rgb[i]))).collect()
}

/// Runs the Blender script with a progress bar of Cycles' samples (on a
/// terminal); a failure's error holds the end of its log.
fn blender(exe: &Path, script: &Path, args: &[String], what: &str, samples: usize) -> Result<f64> {
    use std::io::{BufRead, BufReader, Read};
    let start = Instant::now();
    let mut child = Command::new(exe)
        .args(["-b", "--factory-startup", "--python"])
        .arg(script)
        .arg("--")
        .args(args)
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .map_err(|e| {
            anyhow::anyhow!(
                "cannot run Blender as '{}': {e}; install it (apt-get install blender) or pass --blender PATH",
                exe.display()
            )
        })?;
    let mut stderr = child.stderr.take().expect("piped");
    let errors = std::thread::spawn(move || {
        let mut text = String::new();
        stderr.read_to_string(&mut text).map(|_| text)
    });
    let bar = crate::progress::bar(samples as u64, what);
    let mut log = Vec::new();
    for line in BufReader::new(child.stdout.take().expect("piped")).lines() {
        let line = line.context("reading Blender's output")?;
        // Cycles reports "... | Sample 12/32".
        if let Some(at) = line.rfind("Sample ") {
            if let Some(Ok(n)) = line[at + 7..].split('/').next().map(str::parse) {
                bar.set_position(n);
            }
        }
        log.push(line);
    }
    bar.finish_and_clear();
    let status = child.wait().context("waiting for Blender")?;
    let errors = errors.join().expect("stderr reader").context("reading Blender's errors")?;
    if !status.success() {
        log.extend(errors.lines().map(str::to_string));
        let tail = &log[log.len().saturating_sub(25)..];
        bail!("Blender failed ({status}); the end of its log:\n{}", tail.join("\n"));
    }
    Ok(start.elapsed().as_secs_f64())
}

/// Where the Blender script is: beside the executable's source tree, or
/// given.
pub fn default_script() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/blender/cumulus_blender.py"))
}

/// The comparison of `scene` in `out_dir`.
pub fn compare(
    scene: &Scene,
    out_dir: &Path,
    blender_exe: &Path,
    script: &Path,
    cycles: Cycles,
) -> Result<CompareReport> {
    if !script.is_file() {
        bail!("{}: the Blender script is missing (pass --script)", script.display());
    }
    std::fs::create_dir_all(out_dir).with_context(|| format!("creating {}", out_dir.display()))?;
    let out_dir = out_dir.canonicalize()?;
    // What the comparison needs, whatever the scene asked for.
    let mut scene = scene.clone();
    scene.clouds.truncate(1);
    let at = |name: &str| out_dir.join(name);
    scene.output.vdb = vec![VdbOutput::new(at("compare.vdb"), vec![OutputGrid::Density, OutputGrid::Sh])];
    scene.output.preview = vec![
        PreviewOutput { path: at("preview.exr"), frames: 1, renderer: Renderer::Fourier },
        PreviewOutput { path: at("ray_marched.exr"), frames: 1, renderer: Renderer::Reference },
    ];
    scene.output.gltf = Some(ReportOutput { path: at("compare.glb") });
    scene.output.report = None;
    let start = Instant::now();
    let plan = crate::plan::make_plan(&scene)?;
    let run = crate::pipeline::run(&scene, plan)?;
    let pipeline_seconds = start.elapsed().as_secs_f64();
    let preview_frame = run.render.as_ref().map_or(0.0, |r| r.median_frame_seconds);
    let [w, h] = scene.camera.image;
    let size = format!("{w}x{h}");
    let bg = scene.camera.background;
    let background = format!("{},{},{}", bg[0], bg[1], bg[2]);
    let glb = out_dir.join("compare.glb");
    let mut times = [0.0; 3];
    // The baked material only emits and absorbs: its noise is the volume
    // steps' jitter, small at a few samples, and each sample costs every
    // coefficient's lookup.
    let baked_samples = cycles.samples.min(BAKED_SAMPLES);
    let renders = [
        ("baked", 0, "cycles_baked.exr", baked_samples),
        ("physical", 0, "cycles_physical.exr", cycles.samples),
        ("physical", 1, "cycles_physical_seed1.exr", cycles.samples),
    ];
    for (i, (material, seed, file, samples)) in renders.iter().enumerate() {
        let exr = out_dir.join(file);
        let args: Vec<String> = [
            glb.to_str().unwrap_or_default(),
            "--material",
            material,
            "--render",
            exr.to_str().unwrap_or_default(),
            "--size",
            &size,
            "--samples",
            &samples.to_string(),
            "--bounces",
            &cycles.bounces.to_string(),
            "--seed",
            &seed.to_string(),
            "--background",
            &background,
            // The light stage's ground is in the glb's surroundings; a
            // terrain mesh would count it twice.
            "--without-terrain",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let what = if *material == "baked" { "Cycles baked" } else { "path-traced" };
        times[i] = blender(blender_exe, script, &args, what, *samples)
            .with_context(|| format!("the Cycles render ({material})"))?;
    }
    let preview = picture::read_exr(&out_dir.join("preview.exr"))?;
    let ray_marched = picture::read_exr(&out_dir.join("ray_marched.exr"))?;
    let baked = picture::read_exr(&out_dir.join("cycles_baked.exr"))?;
    let traced = picture::read_exr(&out_dir.join("cycles_physical.exr"))?;
    let traced_second = picture::read_exr(&out_dir.join("cycles_physical_seed1.exr"))?;
    let cloud = cloud_pixels(&[&baked, &traced], bg.map(|c| c as f32));
    let background = (bg[0] + bg[1] + bg[2]) / 3.0;
    let heat: Vec<f64> =
        preview.rgb.iter().zip(&traced.rgb).map(|(a, b)| (mean(*a) - mean(*b)).abs()).collect();
    let scale = heat.iter().cloned().fold(0.0, f64::max);
    // Side by side: the three renders tone-mapped alike, then the heat map
    // (black → red → yellow → white over 0..scale) with its scale bar.
    let exposure = scene.render.exposure as f32;
    let bar = (h / 16).max(4);
    let (sw, sh) = (4 * w, h + bar);
    let mut png = image::RgbImage::new(sw as u32, sh as u32);
    for (col, frame) in [&preview, &baked, &traced].iter().enumerate() {
        let bytes = picture::to_srgb8(frame, exposure);
        for i in 0..w * h {
            png.put_pixel(
                (col * w + i % w) as u32,
                (i / w) as u32,
                image::Rgb([bytes[3 * i], bytes[3 * i + 1], bytes[3 * i + 2]]),
            );
        }
    }
    let ramp = |t: f64| {
        let t = t.clamp(0.0, 1.0) * 3.0;
        let c = |x: f64| (x.clamp(0.0, 1.0) * 255.0) as u8;
        image::Rgb([c(t), c(t - 1.0), c(t - 2.0)])
    };
    for i in 0..w * h {
        png.put_pixel((3 * w + i % w) as u32, (i / w) as u32, ramp(heat[i] / scale.max(1e-12)));
    }
    for x in 0..w {
        for y in 0..bar {
            png.put_pixel((3 * w + x) as u32, (h + y) as u32, ramp(x as f64 / (w - 1).max(1) as f64));
        }
    }
    let side = out_dir.join("compare.png");
    crate::output::write_atomically(&side, |tmp| {
        png.save_with_format(tmp, image::ImageFormat::Png).context("encoding PNG")
    })
    .with_context(|| format!("writing {}", side.display()))?;
    let report = CompareReport {
        image: [w, h],
        cloud_pixels: cloud.iter().filter(|c| **c).count(),
        cycles,
        preview_vs_path_traced: metrics(&preview, &traced, &cloud, exposure)?,
        preview_vs_baked: metrics(&preview, &baked, &cloud, exposure)?,
        baked_vs_path_traced: metrics(&baked, &traced, &cloud, exposure)?,
        ray_marched_vs_path_traced: metrics(&ray_marched, &traced, &cloud, exposure)?,
        path_traced_noise: metrics(&traced_second, &traced, &cloud, exposure)?,
        mean_on_cloud: Means {
            preview: mean_on(&preview, &cloud),
            ray_marched: mean_on(&ray_marched, &cloud),
            baked: mean_on(&baked, &cloud),
            path_traced: mean_on(&traced, &cloud),
            path_traced_second: mean_on(&traced_second, &cloud),
            background,
        },
        heat_map_scale: scale,
        seconds: Times {
            pipeline: pipeline_seconds,
            preview_frame,
            cycles_baked: times[0],
            cycles_path_traced: [times[1], times[2]],
        },
        outputs: vec![side, out_dir.join("compare.json")],
    };
    let json = serde_json::to_string_pretty(&report)?;
    let path = out_dir.join("compare.json");
    crate::output::write_atomically(&path, |tmp| std::fs::write(tmp, &json).context("writing JSON"))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(report)
}
