//! The plan: which stages and effects a scene's outputs need, decided before
//! any work. It is the single gate of the pipeline: a stage or effect that is
//! not in the plan is never run, and the plan says why.

use std::collections::BTreeSet;

use anyhow::{bail, Result};
use serde::Serialize;

use crate::grid::check_allocation;
use crate::scene::{LightEffect, OutputGrid, Scene, SimEffect};
use crate::simulate::effects::{self, Var};

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// Read the cloud's density from the scene's input `.vdb`.
    Load,
    /// Grow the cloud with the Coupled Map Lattice (section 4).
    Simulate,
    /// Billows and wisps finer than the lattice, added to the density
    /// (`[detail]`; crate::detail).
    Detail,
    /// Incident light per voxel as SH coefficients (section 5).
    Light,
    /// Fourier volume rendering of previews (section 6).
    Render,
    /// Write the requested grids as `.vdb` and the scene as glTF (every
    /// output of [`crate::export`]).
    Export,
    /// Write the JSON report (timings, plan, statistics).
    Report,
}

impl Stage {
    pub const ALL: [Stage; 7] = [
        Stage::Load,
        Stage::Simulate,
        Stage::Detail,
        Stage::Light,
        Stage::Render,
        Stage::Export,
        Stage::Report,
    ];
    pub fn name(self) -> &'static str {
        match self {
            Stage::Load => "load",
            Stage::Simulate => "simulate",
            Stage::Detail => "detail",
            Stage::Light => "light",
            Stage::Render => "render",
            Stage::Export => "export",
            Stage::Report => "report",
        }
    }
}

/// Run or skip, and why.
#[derive(Clone, Debug, Serialize)]
pub struct Decision {
    pub name: &'static str,
    pub run: bool,
    pub reason: String,
}

#[derive(Clone, Debug, Serialize)]
pub struct StagePlan {
    pub stage: Stage,
    pub run: bool,
    pub reason: String,
    pub effects: Vec<Decision>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Plan {
    pub scene: String,
    pub stages: Vec<StagePlan>,
    /// Memory the run's grids need, estimated before allocating anything.
    pub estimated_bytes: u64,
}

impl Plan {
    pub fn stage(&self, stage: Stage) -> &StagePlan {
        self.stages.iter().find(|s| s.stage == stage).expect("every stage is planned")
    }
    pub fn runs(&self, stage: Stage) -> bool {
        self.stage(stage).run
    }
    pub fn runs_sim_effect(&self, effect: SimEffect) -> bool {
        self.runs_effect(Stage::Simulate, effect.name())
    }
    pub fn runs_light_effect(&self, effect: LightEffect) -> bool {
        self.runs_effect(Stage::Light, effect.name())
    }
    fn runs_effect(&self, stage: Stage, name: &str) -> bool {
        let s = self.stage(stage);
        s.run && s.effects.iter().any(|e| e.name == name && e.run)
    }

    /// Human-readable form, as `cumulus plan` prints it.
    pub fn to_text(&self) -> String {
        let mut out = format!(
            "plan for scene '{}' (about {} of grids)\n",
            self.scene,
            human_bytes(self.estimated_bytes)
        );
        for s in &self.stages {
            let mark = if s.run { "run " } else { "skip" };
            out += &format!("{mark} {:<9} {}\n", s.stage.name(), s.reason);
            for e in &s.effects {
                let mark = if e.run { "run " } else { "skip" };
                out += &format!("       {mark} {:<20} {}\n", e.name, e.reason);
            }
        }
        out
    }
}

pub fn human_bytes(b: u64) -> String {
    let b = b as f64;
    if b >= (1u64 << 30) as f64 {
        format!("{:.1} GiB", b / (1u64 << 30) as f64)
    } else {
        format!("{:.1} MiB", b / (1u64 << 20) as f64)
    }
}

/// f32 values per cell of the simulation state and its scratch fields (for
/// the effects that run), plus one output grid being written.
fn sim_floats_per_cell(scene: &Scene, effects: &[Decision]) -> u64 {
    let running: Vec<SimEffect> =
        SimEffect::ALL.into_iter().filter(|e| effects.iter().any(|d| d.run && d.name == e.name())).collect();
    (crate::simulate::bytes_per_cell(&scene.simulation, &running) / 4 + 3) as u64
}

pub fn make_plan(scene: &Scene) -> Result<Plan> {
    check_output_paths(scene)?;
    let exports = crate::export::outputs(scene);
    let requested: BTreeSet<OutputGrid> = exports.iter().flat_map(|o| o.grids.iter().copied()).collect();
    let previews = !scene.output.preview.is_empty();
    let wants_light = requested.contains(&OutputGrid::Sh) || previews;
    let wants_density = wants_light || requested.contains(&OutputGrid::Density);
    let sim_only: Vec<OutputGrid> = [OutputGrid::Vapor, OutputGrid::Temperature, OutputGrid::Velocity]
        .into_iter()
        .filter(|g| requested.contains(g))
        .collect();

    if scene.input.is_some() && !sim_only.is_empty() {
        let names: Vec<_> = sim_only.iter().map(|g| g.name()).collect();
        bail!(
            "output grids {} come from the simulation, but the scene reads its cloud from input.vdb: drop them or remove [input]",
            names.join(", ")
        );
    }

    let mut needed_vars = BTreeSet::new();
    if wants_density {
        needed_vars.insert(Var::CloudWater);
    }
    for g in &sim_only {
        needed_vars.insert(match g {
            OutputGrid::Vapor => Var::Vapor,
            OutputGrid::Temperature => Var::Energy,
            _ => Var::Velocity,
        });
    }

    let mut stages = Vec::new();
    let load = scene.input.as_ref();
    stages.push(StagePlan {
        stage: Stage::Load,
        run: load.is_some() && wants_density,
        reason: match load {
            Some(i) if wants_density => format!("density from grid '{}' of {}", i.grid, i.vdb.display()),
            Some(_) => "no output needs the cloud".into(),
            None => "the scene has no [input]; the cloud is simulated".into(),
        },
        effects: vec![],
    });

    let simulate = load.is_none() && !needed_vars.is_empty();
    let sim_effects = plan_sim_effects(scene, simulate, needed_vars.clone());
    let simulate = simulate && scene.simulation.steps > 0;
    if load.is_none() && scene.simulation.steps == 0 && !needed_vars.is_empty() {
        // Without a step there is no cloud, and every output needs one.
        bail!("simulation.steps is 0, but the outputs need the simulated cloud: set simulation.steps or read the cloud from [input]");
    }
    stages.push(StagePlan {
        stage: Stage::Simulate,
        run: simulate,
        reason: if load.is_some() {
            "the cloud is read from the input file".into()
        } else if needed_vars.is_empty() {
            "no output needs the simulation".into()
        } else if scene.simulation.steps == 0 {
            "simulation.steps is 0".into()
        } else {
            let vars: Vec<_> = needed_vars.iter().map(|v| v.name()).collect();
            format!("{} steps for {}", scene.simulation.steps, vars.join(", "))
        },
        effects: sim_effects,
    });

    let has_cloud = (load.is_some() || simulate) && wants_density;
    let detail = has_cloud && scene.detail.is_some();
    stages.push(StagePlan {
        stage: Stage::Detail,
        run: detail,
        reason: match &scene.detail {
            Some(d) if detail => {
                format!("density refined x{} (billow {}, wisp {})", d.refine, d.billow, d.wisp)
            }
            Some(_) => "no output needs the density".into(),
            None => "no [detail]".into(),
        },
        effects: vec![],
    });

    stages.push(StagePlan {
        stage: Stage::Light,
        run: wants_light,
        reason: if wants_light {
            format!(
                "{} SH bands for {}",
                scene.lighting.bands,
                match (previews, requested.contains(&OutputGrid::Sh)) {
                    (true, true) => "the sh grids and the preview",
                    (true, false) => "the preview",
                    _ => "the sh grids",
                }
            )
        } else {
            "no output needs sh grids or a preview".into()
        },
        effects: plan_light_effects(scene, wants_light),
    });
    stages.push(StagePlan {
        stage: Stage::Render,
        run: previews,
        reason: if previews {
            format!("{} preview image(s)", scene.output.preview.len())
        } else {
            "no [[output.preview]]".into()
        },
        effects: vec![],
    });
    stages.push(StagePlan {
        stage: Stage::Export,
        run: !exports.is_empty(),
        reason: if exports.is_empty() {
            let t = crate::export::TABLES;
            format!("no {} or {}", t[..t.len() - 1].join(", "), t[t.len() - 1])
        } else {
            exports.iter().map(|o| o.path.display().to_string()).collect::<Vec<_>>().join(", ")
        },
        effects: vec![],
    });
    stages.push(StagePlan {
        stage: Stage::Report,
        run: scene.output.report.is_some(),
        reason: match &scene.output.report {
            Some(r) => r.path.display().to_string(),
            None => "no [output.report]".into(),
        },
        effects: vec![],
    });

    // Clouds are simulated one after another; each one's grids are kept.
    let cells: u64 = scene.lattice.size.iter().map(|&n| n as u64).product::<u64>();
    let clouds = scene.clouds.len().max(1) as u64;
    let sim_effects = &stages.iter().find(|s| s.stage == Stage::Simulate).expect("planned above").effects;
    let mut floats_per_cell = if simulate { sim_floats_per_cell(scene, sim_effects) } else { 1 };
    // The refined density, and every later stage, has refine³ voxels per cell.
    let fine = match &scene.detail {
        Some(d) if detail => (d.refine as u64).pow(3),
        _ => 1,
    };
    if fine > 1 {
        floats_per_cell += fine;
    }
    if wants_light {
        floats_per_cell += crate::light::floats_per_voxel(&scene.lighting) * fine;
    }
    let estimated_bytes = cells.saturating_mul(floats_per_cell * 4 + (clouds - 1) * 24);
    if load.is_none() {
        let [x, y, z] = scene.lattice.size;
        check_allocation(estimated_bytes as u128, &format!("lattice.size [{x}, {y}, {z}]"))?;
    }
    if previews {
        // A frame's RGB, optical depth and 8-bit copy, and the Fourier
        // patch's four lanes.
        let [w, h] = scene.camera.image;
        check_allocation(w as u128 * h as u128 * 36, &format!("camera.image [{w}, {h}]"))?;
    }
    Ok(Plan { scene: scene.name.clone(), stages, estimated_bytes })
}

/// Every output path, with its key: it must be writable before any work
/// is done, so that a run never fails after writing other files.
fn check_output_paths(scene: &Scene) -> Result<()> {
    let mut outputs: Vec<(String, &std::path::Path)> =
        crate::export::outputs(scene).into_iter().map(|o| (o.key, o.path)).collect();
    for (n, o) in scene.output.preview.iter().enumerate() {
        outputs.push((format!("output.preview.{n}.path"), &o.path));
    }
    if let Some(r) = &scene.output.report {
        outputs.push(("output.report.path".into(), &r.path));
    }
    let mut seen: Vec<(String, std::path::PathBuf)> = Vec::new();
    if let Some(i) = &scene.input {
        seen.push(("input.vdb".into(), normalised(&scene.resolve(&i.vdb))));
    }
    for (key, path) in outputs {
        if path.as_os_str().is_empty() {
            bail!("{key}: the path is empty");
        }
        let text = path.to_str().ok_or_else(|| {
            anyhow::anyhow!(
                "{key}: {} is not valid UTF-8 (the OpenVDB and glTF writers need UTF-8 paths)",
                path.display()
            )
        })?;
        if let Some(c) = text.chars().find(|c| c.is_control()) {
            bail!(
                "{key}: {:?} holds a control character (U+{:04X}); a file name cannot hold NUL, and other control characters are almost always a mistake",
                crate::messages::cut(text, 80),
                c as u32
            );
        }
        let full = scene.resolve(path);
        let shown = crate::messages::cut(&full.display().to_string(), 160);
        if full.is_dir() || path.to_string_lossy().ends_with('/') {
            bail!("{key}: {shown} is a folder, not a file");
        }
        let Some(name) = full.file_name() else { bail!("{key}: {shown} names no file") };
        // The file is first written under a temporary name (output.rs) that
        // adds a prefix: both must fit the file system's 255-byte names.
        if name.len() + crate::output::TEMP_NAME_EXTRA > 255 {
            bail!(
                "{key}: the file name is {} bytes long; at most {} fit (255 less the temporary name's prefix)",
                name.len(),
                255 - crate::output::TEMP_NAME_EXTRA
            );
        }
        let parent = match full.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => std::path::PathBuf::from("."),
        };
        if !parent.is_dir() {
            let what = if parent.exists() { "is not a folder" } else { "does not exist" };
            bail!(
                "{key}: {shown}: the folder {} {what}",
                crate::messages::cut(&parent.display().to_string(), 160)
            );
        }
        crate::output::check_writable(&parent).map_err(|e| {
            anyhow::anyhow!("{key}: {shown}: the folder {} is not writable ({e})", parent.display())
        })?;
        let norm = normalised(&full);
        if let Some((other, _)) = seen.iter().find(|(_, p)| *p == norm) {
            bail!("{key}: {shown} is also the path of {other}; give each output its own file");
        }
        seen.push((key, norm));
    }
    Ok(())
}

/// `path` with its folder canonicalised (the file need not exist), so that
/// `a/./x.vdb` and `a/x.vdb` compare equal.
fn normalised(path: &std::path::Path) -> std::path::PathBuf {
    match (path.parent().and_then(|p| p.canonicalize().ok()), path.file_name()) {
        (Some(dir), Some(name)) => dir.join(name),
        _ => path.to_path_buf(),
    }
}

/// Backward dependency analysis: an enabled effect runs when it writes a
/// variable that an output needs, directly or through another running effect.
fn plan_sim_effects(scene: &Scene, simulate: bool, mut needed: BTreeSet<Var>) -> Vec<Decision> {
    let enabled: BTreeSet<SimEffect> = scene.simulation.effects.iter().copied().collect();
    let mut running = BTreeSet::new();
    loop {
        let before = running.len();
        for &e in &enabled {
            let effect = effects::of(e);
            if effect.writes.iter().any(|v| needed.contains(v)) && running.insert(e) {
                needed.extend(effect.reads.iter().copied());
            }
        }
        if running.len() == before {
            break;
        }
    }
    // Velocity starts at rest.
    let moving = running.iter().any(|&e| effects::of(e).starts_motion);
    effects::REGISTRY
        .iter()
        .map(|effect| {
            let e = effect.id;
            let (run, reason) = if !simulate {
                (false, "the simulation does not run".to_string())
            } else if !enabled.contains(&e) {
                (false, "not in simulation.effects".into())
            } else if !running.contains(&e) {
                let w: Vec<_> = effect.writes.iter().map(|v| v.name()).collect();
                (false, format!("changes only {}, which no output needs", w.join(", ")))
            } else if !moving && effect.needs_motion {
                let starters: Vec<_> =
                    effects::REGISTRY.iter().filter(|e| e.starts_motion).map(|e| e.name).collect();
                (false, format!("velocity stays zero without {}", starters.join(" or ")))
            } else if scene.simulation.steps == 0 {
                (false, "simulation.steps is 0".into())
            } else {
                (true, "enabled and needed".into())
            };
            Decision { name: effect.name, run, reason }
        })
        .collect()
}

fn plan_light_effects(scene: &Scene, light: bool) -> Vec<Decision> {
    crate::light::effects::REGISTRY
        .iter()
        .map(|effect| {
            let (run, reason) = if !light {
                (false, "the light stage does not run".to_string())
            } else if !scene.lighting.effects.contains(&effect.id) {
                (false, "not in lighting.effects".into())
            } else {
                match (effect.idle)(scene) {
                    Some(why) => (false, why.into()),
                    None => (true, "enabled and needed".into()),
                }
            };
            Decision { name: effect.name, run, reason }
        })
        .collect()
}
