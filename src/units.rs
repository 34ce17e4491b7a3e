//! Work units: a scene's work split into pieces that run anywhere, in any
//! order within their stage – the farm's job arrays, and `cumulus run` on
//! one machine alike (it runs the same units in order, so the two give the
//! same files).
//!
//! Stage 1 units are independent: the whole scene (one cloud), each
//! `[[clouds]]` entry (simulated, lit and written on its own), or each
//! `[library]` variant. Stage 2 units start once every stage-1 unit is done:
//! the previews and glTF of a scene of several clouds, composed from the
//! clouds' files, and each frame of a sequence (`simulation.write_every`),
//! lit and previewed from the frame files the simulation wrote. A unit's
//! result depends only on the scene and its index (docs/conventions.md,
//! "Work units and the farm").

use crate::grid::names;
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::export::CloudProducts;
use crate::grid::{Metadata, NamedGrid, ScalarGrid};
use crate::plan::make_plan;
use crate::render::cloud::Cloud;
use crate::scene::{library, suffixed, OutputGrid, PreviewOutput, Scene, VdbOutput};
use crate::simulate::terrain::Terrain;
use crate::vdb::Region;

#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Kind {
    /// The whole scene: it has one cloud.
    Scene,
    Cloud {
        cloud: String,
    },
    Variant {
        variant: usize,
    },
    /// The previews and glTF of a scene of several clouds.
    Compose,
    /// One frame of a sequence: every cloud's frame lit, and its preview.
    Frame {
        frame: usize,
    },
}

#[derive(Clone, Debug, Serialize)]
pub struct Unit {
    pub index: usize,
    /// 1: independent; 2: after every stage-1 unit.
    pub stage: usize,
    #[serde(flatten)]
    pub kind: Kind,
    /// The lattice seed, where the unit simulates.
    pub seed: Option<u64>,
    /// What a library variant varies, by scene key.
    pub parameters: BTreeMap<String, serde_json::Value>,
    /// The files it writes, where a one-machine run writes them.
    pub outputs: Vec<PathBuf>,
    /// The plan's memory estimate for it.
    pub estimated_bytes: u64,
    /// A rough time on one core of this project's machine (see
    /// [`SECONDS_PER_CELL_STEP`]); the farm's time limit is a multiple.
    pub estimated_seconds: f64,
}

impl Unit {
    pub fn label(&self) -> String {
        match &self.kind {
            Kind::Scene => format!("unit {} (the scene)", self.index),
            Kind::Cloud { cloud } => format!("unit {} (cloud '{cloud}')", self.index),
            Kind::Variant { variant } => format!("unit {} (variant {variant})", self.index),
            Kind::Compose => format!("unit {} (previews of all clouds)", self.index),
            Kind::Frame { frame } => format!("unit {} (frame {frame})", self.index),
        }
    }
}

/// Seconds per lattice cell and step of the simulation, and per voxel lit
/// in fast mode, generous: the built-in scene on this machine's two cores
/// took 25–66 s for 144×144×72 cells × 240 steps (0.07–0.18 µs; 0.4–0.6 µs
/// before the step got faster) and 2–3 s to light 287×287×143 voxels
/// (0.2 µs). Rough on purpose: the farm asks for 3× the estimate.
pub const SECONDS_PER_CELL_STEP: f64 = 0.6e-6;
pub const SECONDS_PER_LIT_VOXEL: f64 = 1.2e-6;

fn cells(size: [usize; 3]) -> f64 {
    size.iter().map(|&n| n as f64).product()
}

fn estimate(scene: &Scene) -> f64 {
    let refine = scene.detail.as_ref().map_or(1, |d| d.refine) as f64;
    let sim =
        if scene.input.is_some() { 0.0 } else { cells(scene.lattice.size) * scene.simulation.steps as f64 };
    sim * SECONDS_PER_CELL_STEP + cells(scene.lattice.size) * refine.powi(3) * SECONDS_PER_LIT_VOXEL
}

/// Frame files a sequence writes per cloud (frames 1..=n).
fn frame_count(scene: &Scene) -> usize {
    match scene.simulation.write_every {
        0 => 0,
        every => scene.simulation.steps / every,
    }
}

/// The `.vdb` outputs the simulation writes as frames (no SH grids), and
/// those only a frame unit writes (with SH grids).
fn frame_outputs(scene: &Scene) -> (Vec<&VdbOutput>, Vec<&VdbOutput>) {
    scene.output.vdb.iter().partition(|o| !o.grids.contains(&OutputGrid::Sh))
}

fn frame_tag(frame: usize) -> String {
    format!("{frame:04}")
}

/// Whether a sequence has per-frame work (light or previews) after its simulation.
fn lit_frames(scene: &Scene) -> bool {
    let (_, lit) = frame_outputs(scene);
    frame_count(scene) > 0 && scene.input.is_none() && (!lit.is_empty() || !scene.output.preview.is_empty())
}

fn preview_files(scene: &Scene, suffix: Option<&str>) -> Vec<PathBuf> {
    let mut files = Vec::new();
    for p in &scene.output.preview {
        let mut path = scene.resolve(&p.path);
        if let Some(s) = suffix {
            path = suffixed(&path, s);
            files.push(path);
            continue;
        }
        if p.frames > 1 {
            files.extend((0..p.frames).map(|i| crate::render::picture::numbered(&path, i, p.frames)));
        } else {
            files.push(path);
        }
    }
    files
}

/// The files pipeline::run writes for `scene` (one cloud, named `cloud`).
fn run_outputs(scene: &Scene, cloud: Option<&str>) -> Vec<PathBuf> {
    let mut files = Vec::new();
    let name = |p: PathBuf| match cloud {
        Some(c) => suffixed(&p, c),
        None => p,
    };
    for out in &scene.output.vdb {
        let path = name(scene.resolve(&out.path));
        if !out.grids.contains(&OutputGrid::Sh) && scene.input.is_none() {
            files.extend((1..=frame_count(scene)).map(|f| suffixed(&path, &frame_tag(f))));
        }
        files.push(path);
    }
    files.extend(preview_files(scene, None));
    files.extend(scene.output.report.iter().map(|r| scene.resolve(&r.path)));
    files.extend(scene.output.gltf.iter().map(|r| scene.resolve(&r.path)));
    files
}

/// The sub-scene of cloud `i`: only its own files (the previews and glTF
/// of all clouds are the compose unit's), its report named after it.
fn cloud_scene(scene: &Scene, i: usize) -> Scene {
    let mut s = scene.clone();
    let c = scene.clouds[i].clone();
    s.output.preview.clear();
    s.output.gltf = None;
    if let Some(r) = &mut s.output.report {
        r.path = suffixed(&r.path, &c.name);
    }
    s.clouds = vec![c];
    s
}

/// A scene's units, in order: stage 1, then stage 2.
pub fn units(scene: &Scene) -> Result<Vec<Unit>> {
    let mut list = Vec::new();
    let mut push = |stage, kind, seed, parameters, outputs, s: &Scene, seconds: f64| -> Result<()> {
        let plan = make_plan(s)?;
        list.push(Unit {
            index: list.len(),
            stage,
            kind,
            seed,
            parameters,
            outputs,
            estimated_bytes: plan.estimated_bytes,
            estimated_seconds: seconds,
        });
        Ok(())
    };
    if let Some(lib) = &scene.library {
        for i in 0..lib.count {
            let v = library::variant(scene, i)?;
            let parameters = library::parameters(scene, i)?
                .into_iter()
                .map(|(k, v)| Ok((k, serde_json::to_value(v)?)))
                .collect::<Result<_>>()?;
            push(
                1,
                Kind::Variant { variant: i },
                Some(v.lattice.seed),
                parameters,
                run_outputs(&v, None),
                &v,
                estimate(&v),
            )?;
        }
        return Ok(list);
    }
    if scene.clouds.is_empty() {
        let seed = scene.input.is_none().then_some(scene.lattice.seed);
        push(1, Kind::Scene, seed, BTreeMap::new(), run_outputs(scene, None), scene, estimate(scene))?;
    } else {
        for (i, (name, s)) in scene.per_cloud().into_iter().enumerate() {
            let name = name.expect("a scene with [[clouds]] names them");
            let sub = cloud_scene(scene, i);
            push(
                1,
                Kind::Cloud { cloud: name.clone() },
                Some(s.lattice.seed),
                BTreeMap::new(),
                run_outputs(&sub, Some(&name)),
                &sub,
                estimate(&sub),
            )?;
        }
        if !scene.output.preview.is_empty() || scene.output.gltf.is_some() {
            composed_density(scene)?;
            let mut outputs = preview_files(scene, None);
            outputs.extend(scene.output.gltf.iter().map(|g| scene.resolve(&g.path)));
            let lit: f64 = scene.per_cloud().iter().map(|(_, s)| cells(s.lattice.size)).sum();
            push(2, Kind::Compose, None, BTreeMap::new(), outputs, scene, lit * SECONDS_PER_LIT_VOXEL)?;
        }
    }
    if lit_frames(scene) {
        frame_source(scene)?;
        let (_, lit) = frame_outputs(scene);
        for f in 1..=frame_count(scene) {
            let mut outputs = Vec::new();
            for (cloud, _) in scene.per_cloud() {
                for out in &lit {
                    let path = scene.resolve(&out.path);
                    let path = cloud.as_deref().map_or(path.clone(), |c| suffixed(&path, c));
                    outputs.push(suffixed(&path, &frame_tag(f)));
                }
            }
            outputs.extend(preview_files(scene, Some(&frame_tag(f))));
            // A frame only lights: no simulation to estimate.
            let lit: f64 = scene.per_cloud().iter().map(|(_, s)| cells(s.lattice.size)).sum();
            push(
                2,
                Kind::Frame { frame: f },
                None,
                BTreeMap::new(),
                outputs,
                scene,
                lit * SECONDS_PER_LIT_VOXEL,
            )?;
        }
    }
    Ok(list)
}

/// The output whose files compose reads each cloud's light from: density
/// and SH grids in full floats (or density alone, relit).
fn composed_density(scene: &Scene) -> Result<&VdbOutput> {
    // Read back as cumulus wrote it: full floats, Z-up, metres.
    let full = |o: &&VdbOutput| !o.half && o.frame().is_cumulus() && o.grids.contains(&OutputGrid::Density);
    scene
        .output
        .vdb
        .iter()
        .filter(full)
        .find(|o| o.grids.contains(&OutputGrid::Sh))
        .or_else(|| scene.output.vdb.iter().find(full))
        .with_context(|| {
            format!(
                "scene '{}': the previews and glTF of several clouds are made from each cloud's .vdb; add an [[output.vdb]] with grids = [\"density\", \"sh\"] and half = false (Z-up, metres)",
                scene.name
            )
        })
}

/// The sequence output whose frames hold the density a frame unit lights.
fn frame_source(scene: &Scene) -> Result<&VdbOutput> {
    let (sim, _) = frame_outputs(scene);
    sim.into_iter().find(|o| o.grids.contains(&OutputGrid::Density) && !o.half && o.frame().is_cumulus()).with_context(|| {
        format!(
            "scene '{}': a sequence is lit and previewed frame by frame from the density the simulation writes; add an [[output.vdb]] with grids = [\"density\"] (no \"sh\", half = false)",
            scene.name
        )
    })
}

/// The index box of a cloud's density as the pipeline made it (its
/// lattice, refined by the detail stage when `refined`): reading a sparse
/// file over it gives back the dense grid that was written.
fn lattice_region(scene: &Scene, refined: bool) -> Region {
    let r = if refined { scene.detail.as_ref().map_or(1, |d| d.refine) } else { 1 };
    let hi = scene.lattice.size.map(|n| (n * r) as i32 - 1);
    Region::Bounds([0; 3], hi)
}

/// What one unit did.
#[derive(Clone, Debug, Serialize)]
pub struct UnitReport {
    pub unit: Unit,
    pub seconds: f64,
    /// The pipeline's report, for units that run it.
    pub run: Option<crate::pipeline::RunReport>,
}

/// A cloud as the glTF writer needs it: its density.
struct FileProducts {
    density: ScalarGrid,
    metadata: Metadata,
}

impl CloudProducts for FileProducts {
    fn grids(&self, _: OutputGrid) -> Result<Option<Vec<NamedGrid>>> {
        Ok(None)
    }
    fn metadata(&self) -> &Metadata {
        &self.metadata
    }
    fn density(&self) -> Option<&ScalarGrid> {
        Some(&self.density)
    }
    fn terrain(&self) -> Option<&Terrain> {
        None
    }
}

/// The light stage's settings as `cumulus run` of `scene` uses them.
fn light_settings(scene: &Scene) -> Result<crate::light::Settings> {
    let plan = make_plan(scene)?;
    Ok(crate::light::Settings::from_scene_running(scene, |e| plan.runs_light_effect(e)))
}

/// A lit cloud from `path`'s `density` (and its SH grids, or lit again).
fn lit_cloud(
    scene: &Scene,
    path: &std::path::Path,
    name: &str,
    region: Region,
    relight: bool,
) -> Result<Cloud> {
    if !relight {
        return Cloud::from_file_in(path, region).map(|mut c| {
            c.name = name.to_string();
            c
        });
    }
    let density = crate::vdb::read_scalar(path, names::DENSITY, region)?;
    let lit = crate::light::light(&density, &light_settings(scene)?)
        .with_context(|| format!("lighting {}", path.display()))?;
    Cloud::from_lighting(name, &density, &lit)
}

fn render_previews(scene: &Scene, clouds: &[Cloud], outputs: &[PreviewOutput]) -> Result<()> {
    if outputs.is_empty() {
        return Ok(());
    }
    let (prepared, seconds) =
        crate::render::preview::prepare_all(clouds, &crate::render::preview::settings(scene))?;
    crate::render::preview::write_previews(scene, clouds, &prepared, seconds, outputs, false)?;
    Ok(())
}

fn compose(scene: &Scene) -> Result<()> {
    let source = composed_density(scene)?;
    let relight = !source.grids.contains(&OutputGrid::Sh);
    let files = crate::output::OutputSet::begin();
    let (mut clouds, mut products, mut vdbs) = (Vec::new(), Vec::new(), Vec::new());
    for (name, s) in scene.per_cloud() {
        let name = name.expect("several clouds are named");
        let path = suffixed(&scene.resolve(&source.path), &name);
        let c = lit_cloud(&s, &path, &name, lattice_region(&s, true), relight)
            .with_context(|| format!("cloud '{name}': {} (run its unit first)", path.display()))?;
        products.push((
            Some(name.clone()),
            FileProducts { density: c.sigma_t.clone(), metadata: Metadata::new() },
        ));
        vdbs.push(scene.output.vdb.iter().map(|o| suffixed(&scene.resolve(&o.path), &name)).collect());
        clouds.push(c);
    }
    render_previews(scene, &clouds, &scene.output.preview)?;
    crate::export::gltf::write_scene(scene, &products, &vdbs)?;
    files.commit()
}

/// Frame `f` of a sequence: each cloud's frame file lit and written with
/// its SH grids, then the frame's preview.
fn frame(scene: &Scene, f: usize) -> Result<()> {
    let source = frame_source(scene)?;
    let (_, lit_outputs) = frame_outputs(scene);
    let settings = light_settings(scene)?;
    let files = crate::output::OutputSet::begin();
    let tag = frame_tag(f);
    let mut clouds = Vec::new();
    for (name, s) in scene.per_cloud() {
        let named = |p: &std::path::Path| {
            let p = scene.resolve(p);
            suffixed(&name.as_deref().map_or(p.clone(), |c| suffixed(&p, c)), &tag)
        };
        let path = named(&source.path);
        let info = crate::vdb::inspect(&path, false)
            .with_context(|| format!("frame {f}: {} (run the simulation's unit first)", path.display()))?;
        let names: Vec<&str> = info.grids.iter().map(|g| g.name.as_str()).collect();
        let grids = crate::vdb::read_grids(&path, &names, lattice_region(&s, false))?;
        let Some(density) = grids.iter().find(|g| g.name == names::DENSITY) else {
            bail!("{}: no grid named 'density' (it has: {})", path.display(), names.join(", "));
        };
        let density = crate::lit_file::density_of(&path, density.clone())?;
        let lit = crate::light::light(&density, &settings)
            .with_context(|| format!("lighting {}", path.display()))?;
        let lit_grids = crate::light::lit_grid::LitGrids::from_lighting(&density, &lit)?;
        let mut meta = info.metadata.clone();
        meta.extend(crate::light::lit_grid::metadata(&lit));
        for out in &lit_outputs {
            let mut named_grids = Vec::new();
            for g in &out.grids {
                match g {
                    OutputGrid::Sh => named_grids.extend(lit_grids.grids()),
                    other => {
                        let i = grids.iter().position(|n| n.name == other.name()).with_context(|| {
                            format!(
                                "output {}: grid '{}' is not in the frame file {}",
                                out.path.display(),
                                other.name(),
                                path.display()
                            )
                        })?;
                        named_grids.push(grids[i].clone());
                    }
                }
            }
            crate::export::vdb::write_in_frame(
                &named(&out.path),
                named_grids,
                meta.clone(),
                &out.frame(),
                out.half,
            )?;
        }
        clouds.push(Cloud::from_lit(name.as_deref().unwrap_or(&scene.name), density, lit_grids));
    }
    let previews: Vec<PreviewOutput> = scene
        .output
        .preview
        .iter()
        .map(|p| PreviewOutput { path: suffixed(&p.path, &tag), frames: 1, renderer: p.renderer })
        .collect();
    render_previews(scene, &clouds, &previews)?;
    files.commit()
}

/// Runs one unit.
pub fn run(scene: &Scene, unit: &Unit) -> Result<UnitReport> {
    let start = Instant::now();
    let pipeline = |s: &Scene| crate::pipeline::run(s, make_plan(s)?).map(Some);
    let run = match &unit.kind {
        Kind::Scene => pipeline(scene)?,
        Kind::Variant { variant } => pipeline(&library::variant(scene, *variant)?)?,
        Kind::Cloud { cloud } => {
            let i = scene
                .clouds
                .iter()
                .position(|c| &c.name == cloud)
                .expect("the unit names a cloud of the scene");
            pipeline(&cloud_scene(scene, i))?
        }
        Kind::Compose => {
            compose(scene)?;
            None
        }
        Kind::Frame { frame: f } => {
            frame(scene, *f)?;
            None
        }
    };
    Ok(UnitReport { unit: unit.clone(), seconds: start.elapsed().as_secs_f64(), run })
}

/// Which units a command runs.
#[derive(Clone, Copy, Debug)]
pub enum Selection {
    All,
    One(usize),
    /// `--shard I/N`: the units whose index is I modulo N.
    Shard(usize, usize),
}

impl Selection {
    /// `I/N` of `--shard`.
    pub fn parse_shard(text: &str) -> Result<Selection> {
        let parsed =
            text.split_once('/').and_then(|(i, n)| Some((i.trim().parse().ok()?, n.trim().parse().ok()?)));
        match parsed {
            Some((i, n)) if n > 0 && i < n => Ok(Selection::Shard(i, n)),
            _ => bail!("--shard must be I/N with 0 <= I < N, got '{text}'"),
        }
    }
}

/// The units `selection` picks of `scene`'s, checked against their count.
pub fn select(scene: &Scene, selection: Selection) -> Result<Vec<Unit>> {
    let all = units(scene)?;
    match selection {
        Selection::All => Ok(all),
        Selection::One(i) => {
            if i >= all.len() {
                bail!(
                    "unit {i} is out of range: scene '{}' has {} units (0..={})",
                    scene.name,
                    all.len(),
                    all.len() - 1
                );
            }
            Ok(vec![all[i].clone()])
        }
        Selection::Shard(i, n) => Ok(all.into_iter().filter(|u| u.index % n == i).collect()),
    }
}

/// Runs `units` in order, naming the unit that fails.
pub fn run_units(scene: &Scene, units: &[Unit]) -> Result<Vec<UnitReport>> {
    units
        .iter()
        .map(|u| run(scene, u).with_context(|| format!("scene '{}', {}", scene.name, u.label())))
        .collect()
}
