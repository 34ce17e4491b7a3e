//! `cumulus run`: the stages of the plan, in order, each timed.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{bail, Context, Result};
use serde::Serialize;

use crate::grid::{ScalarGrid, VectorGrid};
use crate::plan::{Plan, Stage};
use crate::render::{self, cloud::Cloud};
use crate::scene::{LightEffect, OutputGrid, Scene, SimEffect};
use crate::simulate::{SimReport, Simulation};
use crate::vdb::{self, Meta, Metadata, NamedGrid, Region, WriteOptions};

#[derive(Clone, Debug, Serialize)]
pub struct StageTime {
    pub stage: Stage,
    pub seconds: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct RunReport {
    pub plan: Plan,
    pub times: Vec<StageTime>,
    pub outputs: Vec<PathBuf>,
    /// One report per simulated cloud.
    pub simulation: Vec<SimReport>,
    /// One report per lit cloud.
    pub lighting: Vec<crate::light::LightReport>,
    /// The previews, when the scene asks for any.
    pub render: Option<render::command::RenderReport>,
}

/// What the stages have produced so far.
#[derive(Default)]
struct Products {
    density: Option<ScalarGrid>,
    vapor: Option<ScalarGrid>,
    temperature: Option<ScalarGrid>,
    velocity: Option<VectorGrid>,
    /// The light stage's result as it is written, for the renderer and export.
    lighting: Option<crate::light::lit_grid::LitGrids>,
    /// Metadata describing how the grids were made.
    metadata: Metadata,
}

impl Products {
    /// The grids an output name stands for (`sh`: every SH grid), or None
    /// when no stage made them.
    fn grids(&self, g: OutputGrid) -> Result<Option<Vec<NamedGrid>>> {
        let one = |g: Option<NamedGrid>| g.map(|g| vec![g]);
        Ok(match g {
            OutputGrid::Density => one(self.density.clone().map(|d| NamedGrid::fog("density", d))),
            OutputGrid::Vapor => one(self.vapor.clone().map(|d| NamedGrid::fog("vapor", d))),
            OutputGrid::Temperature => {
                one(self.temperature.clone().map(|d| NamedGrid::fog("temperature", d)))
            }
            OutputGrid::Velocity => one(self.velocity.clone().map(|v| NamedGrid::vector("velocity", v))),
            OutputGrid::Sh => self.lighting.as_ref().map(|l| l.grids()),
        })
    }
}

/// Runs the plan; its output files appear together when it has succeeded
/// (an [`OutputSet`](crate::output::OutputSet)), none of them on an error.
pub fn run(scene: &Scene, plan: Plan) -> Result<RunReport> {
    let files = crate::output::OutputSet::begin();
    // One entry per cloud: its name (for file names) and what it produced.
    let mut clouds: Vec<(Option<String>, Products)> = Vec::new();
    let mut times = Vec::new();
    let mut outputs = Vec::new();
    let mut simulation = Vec::new();
    let mut lighting = Vec::new();
    let mut render_report = None;
    for stage in Stage::ALL {
        if !plan.runs(stage) || stage == Stage::Report {
            continue;
        }
        let start = Instant::now();
        match stage {
            Stage::Load => {
                let input = scene.input.as_ref().expect("the plan loads only with an [input]");
                let path = scene.resolve(&input.vdb);
                let density = vdb::read_scalar(&path, &input.grid, Region::Active)?;
                if let Some([i, j, k]) =
                    density.data().iter().position(|v| !v.is_finite()).map(|n| density.coords(n))
                {
                    bail!("{}: grid '{}' is not finite at voxel ({i}, {j}, {k})", path.display(), input.grid);
                }
                clouds.push((None, Products { density: Some(density), ..Products::default() }));
            }
            Stage::Simulate => {
                for (name, cloud_scene) in scene.per_cloud() {
                    let (report, products, frames) = simulate(&cloud_scene, name.as_deref(), &plan)?;
                    simulation.push(report);
                    outputs.extend(frames);
                    clouds.push((name, products));
                }
            }
            Stage::Light => {
                let settings = crate::light::Settings::from_scene_running(scene, |e: LightEffect| {
                    plan.runs_light_effect(e)
                });
                for (name, products) in &mut clouds {
                    let density = products.density.as_ref().expect("the plan lights only a density");
                    let lit = crate::light::light(density, &settings).with_context(|| match name {
                        Some(n) => format!("lighting cloud '{n}'"),
                        None => "lighting".to_string(),
                    })?;
                    products.metadata.extend(crate::light::lit_grid::metadata(&lit));
                    products.lighting = Some(crate::light::lit_grid::LitGrids::from_lighting(density, &lit)?);
                    lighting.push(lit.report);
                }
            }
            Stage::Render => {
                let lit: Vec<Cloud> = clouds
                    .iter()
                    .map(|(name, p)| {
                        let name = name.clone().unwrap_or_else(|| scene.name.clone());
                        let (Some(d), Some(l)) = (&p.density, &p.lighting) else {
                            bail!("cloud '{name}': the preview needs its density and light");
                        };
                        Ok(Cloud::from_lit(&name, d.clone(), l.clone()))
                    })
                    .collect::<Result<_>>()?;
                let (prepared, spectra_seconds) =
                    render::command::prepare_all(&lit, &render::command::settings(scene))?;
                let r = render::command::write_previews(
                    scene,
                    &lit,
                    &prepared,
                    spectra_seconds,
                    &scene.output.preview,
                    false,
                )?;
                outputs.extend(r.outputs.iter().cloned());
                render_report = Some(r);
            }
            Stage::Export => {
                let mut vdbs = Vec::new();
                for (name, products) in &clouds {
                    let written = export(scene, name.as_deref(), products, None)?;
                    if let (Some(vdb), Some(d)) = (written.first(), &products.density) {
                        vdbs.push(crate::glb::GlbCloud {
                            name: name.clone().unwrap_or_else(|| scene.name.clone()),
                            vdb: vdb.clone(),
                            origin: d.origin(),
                            voxel_size: d.voxel_size(),
                        });
                    }
                    outputs.extend(written);
                }
                if let Some(out) = &scene.output.gltf {
                    let boxes: Vec<_> =
                        clouds.iter().filter_map(|(_, p)| p.density.as_ref()).map(grid_box).collect();
                    let path = scene.resolve(&out.path);
                    if boxes.is_empty() {
                        bail!(
                            "{}: the glTF scene needs a cloud to frame; no stage produced a density",
                            path.display()
                        );
                    }
                    let camera = render::command::scene_camera(scene, &boxes);
                    let mut terrains = Vec::new();
                    for (cloud, s) in scene.per_cloud() {
                        if let Some(terrain) = crate::simulate::terrain::Terrain::for_scene(&s)? {
                            terrains.push(crate::glb::GroundMesh {
                                name: cloud.map_or("terrain".into(), |c| format!("terrain_{c}")),
                                terrain,
                                voxel_size: s.lattice.voxel_size,
                                origin: s.lattice.origin,
                            });
                        }
                    }
                    let sun = &scene.sun;
                    let v = |a: [f64; 3]| glam::Vec3::new(a[0] as f32, a[1] as f32, a[2] as f32);
                    crate::glb::write(
                        &path,
                        &crate::glb::SceneGlb {
                            camera: &camera,
                            sun_direction: v(sun.direction),
                            sun_color: sun.color.map(|c| c as f32),
                            sun_irradiance: sun.intensity as f32,
                            clouds: vdbs,
                            terrains,
                            ground_albedo: scene.ground.albedo as f32,
                            // Every effect the scene lists, not only those the plan runs: without
                            // a light stage it runs none, and it drops the ground when neither a
                            // direct sun nor a sky shines, though the light model still lights the
                            // ground by the sun (`Settings::components`). Kept: the .glb is as before.
                            surroundings: crate::light::Settings::from_scene(scene).surroundings(),
                        },
                    )?;
                    outputs.push(path);
                }
            }
            Stage::Report => unreachable!(),
        }
        times.push(StageTime { stage, seconds: start.elapsed().as_secs_f64() });
    }
    let mut report = RunReport { plan, times, outputs, simulation, lighting, render: render_report };
    if let Some(r) = &scene.output.report {
        let path = scene.resolve(&r.path);
        report.outputs.push(path.clone());
        let json = serde_json::to_string_pretty(&report)?;
        crate::output::write_text(&path, &json)?;
    }
    files.commit()?;
    Ok(report)
}

/// Writes the scene's `.vdb` outputs for one cloud (`cloud.vdb` →
/// `cloud_<name>.vdb` when the scene has several); with `frame`, as numbered
/// files (`cloud_0001.vdb`, a sequence Blender imports as one) and only those
/// outputs whose grids exist at that point.
/// World box of a grid's voxels (centres ± h/2).
fn grid_box(g: &ScalarGrid) -> (glam::Vec3, glam::Vec3) {
    let h = g.voxel_size() as f32;
    let o = glam::Vec3::from_array(g.origin().map(|c| c as f32));
    let d = glam::Vec3::from_array(g.dims().map(|n| n as f32));
    (o - glam::Vec3::splat(h / 2.0), o + (d - glam::Vec3::splat(0.5)) * h)
}

fn export(
    scene: &Scene,
    cloud: Option<&str>,
    products: &Products,
    frame: Option<usize>,
) -> Result<Vec<PathBuf>> {
    let mut written = Vec::new();
    for out in &scene.output.vdb {
        let grids = out.grids.iter().map(|g| products.grids(*g)).collect::<Result<Vec<_>>>()?;
        if frame.is_some() && grids.iter().any(Option::is_none) {
            continue;
        }
        let mut named = Vec::new();
        for (g, grid) in out.grids.iter().zip(grids) {
            match grid {
                Some(grid) => named.extend(grid),
                None => {
                    bail!("output {}: no stage of this run produced grid '{}'", out.path.display(), g.name())
                }
            }
        }
        let mut meta = products.metadata.clone();
        meta.insert("scene".into(), Meta::String(scene.name.clone()));
        meta.insert("creator".into(), Meta::String(format!("cumulus {}", env!("CARGO_PKG_VERSION"))));
        let mut path = scene.resolve(&out.path);
        if let Some(name) = cloud {
            path = suffixed(&path, name);
        }
        if let Some(n) = frame {
            path = suffixed(&path, &format!("{n:04}"));
        }
        vdb::write(&path, &named, &meta, &WriteOptions { half: out.half, ..Default::default() })?;
        written.push(path);
    }
    Ok(written)
}

/// `dir/cloud.vdb` and "0007" → `dir/cloud_0007.vdb`.
pub fn suffixed(path: &Path, suffix: &str) -> PathBuf {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let ext = path.extension().map(|e| format!(".{}", e.to_string_lossy())).unwrap_or_default();
    path.with_file_name(format!("{stem}_{suffix}{ext}"))
}

/// Simulates one cloud, writing its animation frames on the way.
fn simulate(scene: &Scene, cloud: Option<&str>, plan: &Plan) -> Result<(SimReport, Products, Vec<PathBuf>)> {
    let effects: Vec<SimEffect> = SimEffect::ALL.into_iter().filter(|e| plan.runs_sim_effect(*e)).collect();
    let mut sim = Simulation::new(scene, &effects)?;
    let every = scene.simulation.write_every;
    let mut frames = Vec::new();
    let report = sim.run(scene.simulation.steps, |sim| {
        if every > 0 && sim.step % every == 0 {
            let p = products_of(scene, &effects, sim);
            frames.extend(export(scene, cloud, &p, Some(sim.step / every))?);
        }
        Ok(())
    })?;
    Ok((report, products_of(scene, &effects, &sim), frames))
}

fn products_of(scene: &Scene, effects: &[SimEffect], sim: &Simulation) -> Products {
    let mut m = Metadata::new();
    let s = &scene.simulation;
    m.insert("step".into(), Meta::Int(sim.step as i64));
    m.insert("seed".into(), Meta::Int(scene.lattice.seed as i64));
    // Grids are sparse; the lattice's own box lets a reader place them in it.
    m.insert("lattice_size".into(), Meta::Vec3(scene.lattice.size.map(|n| n as f64)));
    m.insert("effects".into(), Meta::String(effects.iter().map(|e| e.name()).collect::<Vec<_>>().join(",")));
    for (k, v) in [
        ("viscosity", s.viscosity),
        ("pressure", s.pressure),
        ("vapor_diffusion", s.vapor_diffusion),
        ("thermal_diffusion", s.thermal_diffusion),
        ("buoyancy", s.buoyancy),
        ("water_weight", s.water_weight),
        ("phase_rate", s.phase_rate),
        ("latent_heat", s.latent_heat),
        ("extinction", s.extinction),
    ] {
        m.insert(format!("cml_{k}"), Meta::Float(v));
    }
    m.insert(
        "density_units".into(),
        Meta::String(format!("extinction in 1/world-unit = {} x cloud water in g/kg", s.extinction)),
    );
    Products {
        density: Some(sim.density()),
        vapor: Some(sim.vapor()),
        temperature: Some(sim.temperature()),
        velocity: Some(sim.velocity()),
        lighting: None,
        metadata: m,
    }
}
