//! `cumulus render`: previews of lit `.vdb` files (or saved spectra) with
//! the scene's camera and render settings, adjusted by the options.

use crate::grid::names;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{anyhow, bail, Context, Result};

use super::{load_scene, print_json, InputFrameArgs};
use crate::grid::frame::FrameChoice;
use crate::render::cloud::Cloud;
use crate::render::preview::{prepare_all, settings, write_previews, RenderReport};
use crate::render::spectra_file;
use crate::scene::{PreviewOutput, Renderer, Scene};

#[derive(clap::Args)]
#[command(allow_negative_numbers = true)]
pub struct Args {
    /// Lit .vdb files (density + sh_* grids; a bare density is lit first) or .cuspec spectra; one cloud each
    #[arg(required = true)]
    inputs: Vec<PathBuf>,
    /// Output image: .png (tone-mapped) or .exr (linear); numbered when --frames > 1
    #[arg(short, long, default_value = "preview.png")]
    output: PathBuf,
    /// Scene whose [camera], [render] and (for bare densities) [lighting] to use (the default scene's without)
    #[arg(long)]
    scene: Option<PathBuf>,
    /// View direction X,Y,Z (the camera looks along it)
    #[arg(long, value_delimiter = ',', value_name = "X,Y,Z", allow_hyphen_values = true)]
    direction: Option<Vec<f64>>,
    /// Image size WIDTHxHEIGHT
    #[arg(long, value_name = "WxH")]
    size: Option<String>,
    /// Width of the view in world units (0 frames the clouds)
    #[arg(long)]
    view_width: Option<f64>,
    #[arg(long, value_enum)]
    interpolation: Option<crate::scene::Interpolation>,
    /// Zero padding of the spectra: 1 or 2
    #[arg(long)]
    padding: Option<usize>,
    /// Divide the volumes by the interpolation kernel's roll-off first
    #[arg(long)]
    premultiply: bool,
    /// Depth cue: psi (the paper's), linear (Totsuka & Levoy) or none
    #[arg(long, value_enum)]
    depth: Option<crate::scene::DepthCue>,
    /// Multiply radiance by this before tone mapping (PNG)
    #[arg(long)]
    exposure: Option<f64>,
    /// Slabs per cloud across the axis nearest the view, composited in depth (1: the paper's method)
    #[arg(long)]
    slabs: Option<usize>,
    /// Storage of the spectra: half (bfloat16) or full (f32, twice the memory)
    #[arg(long, value_enum)]
    spectra: Option<crate::scene::Precision>,
    /// One volume for the whole file instead of spectra per connected cloud composited in depth
    #[arg(long)]
    no_per_cloud: bool,
    #[command(flatten)]
    input_frame: InputFrameArgs,
    /// Frames of an orbit about the vertical axis (numbered files)
    #[arg(long, default_value_t = 1)]
    frames: usize,
    /// What orbits across the frames: the camera, or the sun (each frame
    /// relit from the density with the scene's [lighting]; .vdb inputs only)
    #[arg(long, value_enum, default_value_t = Orbit::Camera)]
    orbit: Orbit,
    /// Also ray-march the first frame (exact transmittance), write it as NAME_reference.EXT and report the difference
    #[arg(long)]
    reference: bool,
    /// Save the spectra to this .cuspec file, to render again without rebuilding them
    #[arg(long)]
    save_spectra: Option<PathBuf>,
    /// Print JSON instead of text
    #[arg(long)]
    json: bool,
}

/// What turns about the vertical axis across `--frames`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Orbit {
    Camera,
    Sun,
}

pub fn run(a: Args) -> Result<()> {
    let mut scene = load_scene(&a.scene)?;
    if let Some(v) = &a.direction {
        let [x, y, z] = v[..] else { bail!("--direction takes three numbers X,Y,Z, got {}", v.len()) };
        scene.camera.direction = [x, y, z];
    }
    if let Some(s) = &a.size {
        let parsed = s.split_once('x').and_then(|(w, h)| Some([w.parse().ok()?, h.parse().ok()?]));
        scene.camera.image =
            parsed.ok_or_else(|| anyhow!("--size {s:?}: expected WIDTHxHEIGHT, e.g. 512x256"))?;
    }
    if let Some(w) = a.view_width {
        scene.camera.width = w;
    }
    let r = &mut scene.render;
    if let Some(i) = a.interpolation {
        r.interpolation = i;
    }
    if let Some(p) = a.padding {
        r.padding = p;
    }
    if a.premultiply {
        r.premultiply = true;
    }
    if let Some(d) = a.depth {
        r.depth = d;
    }
    if let Some(e) = a.exposure {
        r.exposure = e;
    }
    if let Some(k) = a.slabs {
        r.slabs = k;
    }
    if a.no_per_cloud {
        r.per_cloud = false;
    }
    if let Some(p) = a.spectra {
        r.spectra = p;
    }
    scene.validate_values().map_err(|e| anyhow!("{e:#}").context("command-line render options"))?;
    let report = render_files(&scene, &a)?;
    if a.json {
        print_json(&report)?;
    } else {
        print!("{}", report.to_text());
        for p in &report.outputs {
            println!("wrote {}", p.display());
        }
    }
    Ok(())
}

fn is_spectra(path: &Path) -> bool {
    path.extension().is_some_and(|e| e.eq_ignore_ascii_case("cuspec"))
}

/// Loads a `.vdb` as lit clouds, lighting it with the scene's lighting
/// first when it has a density but no SH grids (a file from another tool).
/// With `render.per_cloud` each group of clouds is read over its own box
/// ([`crate::render::pieces::read_groups`]).
/// The file is stood in cumulus's frame from its own (`frame`, else what it
/// records) before it is lit or rendered.
fn load_clouds(path: &Path, scene: &Scene, frame: &FrameChoice) -> Result<Vec<Cloud>> {
    let info = crate::vdb::inspect(path, false)?;
    if info.grids.iter().any(|g| crate::light::lit_grid::is_coefficient_grid(&g.name)) {
        return if scene.render.per_cloud {
            crate::render::pieces::read_groups(path, &info, settings(scene).threshold, frame)
        } else {
            Ok(vec![Cloud::from_listed_file_in(path, &info, frame)?])
        };
    }
    crate::lit_file::find(path, &info, names::DENSITY)?;
    eprintln!("{}: no SH grids; lighting it with the scene's [lighting] first", path.display());
    let frame = frame.resolve(&info.metadata).with_context(|| path.display().to_string())?;
    let density = crate::lit_file::read_density(path, &info, names::DENSITY, &frame)?;
    let lit = crate::light::light(&density, &crate::light::Settings::from_scene(scene))
        .with_context(|| format!("lighting {}", path.display()))?;
    let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    Ok(vec![Cloud::from_lighting(&name, &density, &lit)?])
}

/// `cumulus render`: every input is one cloud (a lit `.vdb`, or all the
/// clouds of a `.cuspec`), rendered together with the scene's camera.
fn render_files(scene: &Scene, request: &Args) -> Result<RenderReport> {
    let ext = request.output.extension().and_then(|e| e.to_str()).unwrap_or("").to_ascii_lowercase();
    if !matches!(ext.as_str(), "png" | "exr") {
        bail!("{}: the output must end in .png or .exr", request.output.display());
    }
    if !(1..=crate::scene::MAX_FRAMES).contains(&request.frames) {
        bail!("--frames must be 1..={}, got {}", crate::scene::MAX_FRAMES, request.frames);
    }
    if request.orbit == Orbit::Sun {
        return render_sun_orbit(scene, request);
    }
    let settings = settings(scene);
    // Frames, reference and spectra appear together, or none of them.
    let files = crate::output::OutputSet::begin();
    let mut clouds = Vec::new();
    let mut prepared = Vec::new();
    let start = Instant::now();
    for input in &request.inputs {
        if is_spectra(input) {
            prepared.extend(spectra_file::load(input)?);
        } else {
            clouds.extend(load_clouds(input, scene, &request.input_frame.choice())?);
        }
    }
    if !clouds.is_empty() && !prepared.is_empty() && request.reference {
        bail!("the reference needs every cloud as a .vdb; do not mix them with .cuspec inputs");
    }
    let loaded = !prepared.is_empty();
    let (mut built, _) = prepare_all(&clouds, &settings)?;
    prepared.append(&mut built);
    for p in &mut prepared {
        // A view's interpolation can change after the spectra were made.
        p.interpolation = settings.interpolation;
    }
    let spectra_seconds = start.elapsed().as_secs_f64();
    if let Some(path) = &request.save_spectra {
        spectra_file::save(path, &prepared)?;
    }
    // A path on the command line is the user's, relative to where they are,
    // not to the --scene file's folder (which the scene's own paths are).
    let path = std::path::absolute(&request.output)
        .with_context(|| format!("{}: cannot make the output path absolute", request.output.display()))?;
    let output = PreviewOutput { path, frames: request.frames, renderer: Renderer::Fourier };
    let reference_clouds = if loaded { &[] } else { &clouds[..] };
    let mut report =
        write_previews(scene, reference_clouds, &prepared, spectra_seconds, &[output], request.reference)?;
    if let Some(path) = &request.save_spectra {
        report.outputs.push(path.clone());
    }
    files.commit()?;
    Ok(report)
}

/// `--orbit sun`: the camera stays, the sun turns about the vertical axis
/// (its elevation kept), and every frame is lit again from the inputs'
/// densities with the scene's `[lighting]`, then rendered. The report gives
/// each frame's relighting time.
fn render_sun_orbit(scene: &Scene, request: &Args) -> Result<RenderReport> {
    if let Some(input) = request.inputs.iter().find(|i| is_spectra(i)) {
        bail!(
            "{}: --orbit sun relights the density, so it needs .vdb inputs, not saved spectra",
            input.display()
        );
    }
    if request.save_spectra.is_some() {
        bail!("--save-spectra keeps one frame's light; it does not go with --orbit sun");
    }
    let frame = request.input_frame.choice();
    let mut densities = Vec::new();
    for path in &request.inputs {
        let info = crate::vdb::inspect(path, false)?;
        crate::lit_file::find(path, &info, names::DENSITY)?;
        let f = frame.resolve(&info.metadata).with_context(|| path.display().to_string())?;
        let name = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
        densities.push((name, crate::lit_file::read_density(path, &info, names::DENSITY, &f)?));
    }
    let path = std::path::absolute(&request.output)
        .with_context(|| format!("{}: cannot make the output path absolute", request.output.display()))?;
    let files = crate::output::OutputSet::begin();
    let mut report: Option<RenderReport> = None;
    let (mut relight, mut spectra, mut frame_seconds) = (Vec::new(), 0.0, Vec::new());
    for i in 0..request.frames {
        let mut lit_scene = scene.clone();
        let [x, y, z] = scene.sun.direction;
        let turn = std::f64::consts::TAU * i as f64 / request.frames as f64;
        lit_scene.sun.direction = [x * turn.cos() - y * turn.sin(), x * turn.sin() + y * turn.cos(), z];
        let light_settings = crate::light::Settings::from_scene(&lit_scene);
        let t = Instant::now();
        let mut clouds = Vec::new();
        for (name, density) in &densities {
            let lit = crate::light::light(density, &light_settings)
                .with_context(|| format!("relighting {name}"))?;
            clouds.push(Cloud::from_lighting(name, density, &lit)?);
        }
        relight.push(t.elapsed().as_secs_f64());
        let (prepared, seconds) = prepare_all(&clouds, &settings(&lit_scene))?;
        spectra += seconds;
        let target = if request.frames > 1 {
            crate::render::picture::numbered(&path, i, request.frames)
        } else {
            path.clone()
        };
        let output = PreviewOutput { path: target, frames: 1, renderer: Renderer::Fourier };
        let r =
            write_previews(&lit_scene, &clouds, &prepared, seconds, &[output], request.reference && i == 0)?;
        frame_seconds.push(r.first_frame_seconds);
        match &mut report {
            None => report = Some(r),
            Some(first) => first.outputs.extend(r.outputs),
        }
    }
    let mut report = report.expect("at least one frame");
    frame_seconds.sort_by(f64::total_cmp);
    (report.frames, report.spectra_seconds, report.relight_seconds) = (request.frames, spectra, relight);
    report.median_frame_seconds = frame_seconds[frame_seconds.len() / 2];
    files.commit()?;
    Ok(report)
}
