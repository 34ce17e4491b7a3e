//! The plan: stages and effects run only when an output needs them.

use crate::common;

use common::*;
use cumulus::grid::{self, Metadata, NamedGrid, ScalarGrid};
use cumulus::plan::{make_plan, Plan, Stage};
use cumulus::scene::{LightEffect, Scene, SimEffect};
use cumulus::vdb::{self, Region, WriteOptions};

fn plan_of(scene_toml: &str) -> Plan {
    make_plan(&Scene::parse(scene_toml, ".".into()).unwrap()).unwrap()
}

/// The default scene with its outputs replaced by `outputs`.
fn with_outputs(outputs: &str) -> String {
    let head = &PAPER_SCENE[..PAPER_SCENE.find("[[output.vdb]]").unwrap()];
    format!("{head}{outputs}")
}

fn reason(plan: &Plan, stage: Stage, effect: &str) -> String {
    plan.stage(stage).effects.iter().find(|e| e.name == effect).unwrap().reason.clone()
}

/// The effects the default scene lists (the paper's CML; the others are
/// off unless a scene asks for them).
fn listed() -> Vec<SimEffect> {
    Scene::parse(&PAPER_SCENE, ".".into()).unwrap().simulation.effects
}

/// The default scene asking also for SH grids and a preview.
fn everything() -> String {
    format!(
        "{}\n[[output.vdb]]\npath = \"sh.vdb\"\ngrids = [\"sh\"]\n[[output.preview]]\npath = \"p.png\"\n",
        *PAPER_SCENE
    )
}

#[test]
fn a_scene_asking_for_everything_runs_every_stage_and_effect() {
    let plan = plan_of(&everything());
    for stage in [Stage::Simulate, Stage::Light, Stage::Render, Stage::Export, Stage::Report] {
        assert!(plan.runs(stage), "{stage:?}");
    }
    assert!(!plan.runs(Stage::Load));
    // Every effect the scene lists; the ones it does not (the effects
    // beyond the paper's CML) never run.
    for e in SimEffect::ALL {
        assert_eq!(plan.runs_sim_effect(e), listed().contains(&e), "{e:?}");
    }
    assert!(LightEffect::ALL.iter().all(|e| plan.runs_light_effect(*e)));
}

#[test]
fn effects_no_output_needs_are_skipped_with_a_reason() {
    let plan = plan_of(
        &with_outputs("[[output.vdb]]\npath = \"t.vdb\"\ngrids = [\"temperature\"]\n")
            .replace(
                "effects = [\"viscosity_pressure\", \"advection\", \"vapor_diffusion\", \"thermal_diffusion\", \"buoyancy\", \"phase_transition\"]",
                "effects = [\"vapor_diffusion\", \"thermal_diffusion\"]",
            ),
    );
    assert!(plan.runs(Stage::Simulate));
    assert!(plan.runs_sim_effect(SimEffect::ThermalDiffusion));
    assert!(!plan.runs_sim_effect(SimEffect::VaporDiffusion));
    assert!(reason(&plan, Stage::Simulate, "vapor_diffusion").contains("no output needs"));
    assert!(reason(&plan, Stage::Simulate, "buoyancy").contains("not in simulation.effects"));
    for stage in [Stage::Light, Stage::Render] {
        assert!(!plan.runs(stage), "{stage:?}");
    }
    assert!(plan.stage(Stage::Light).reason.contains("no output needs"));
}

#[test]
fn temperature_alone_still_needs_phase_change_and_vapor() {
    // Latent heat couples temperature to vapour: the dependency analysis follows it.
    let plan = plan_of(&with_outputs("[[output.vdb]]\npath = \"t.vdb\"\ngrids = [\"temperature\"]\n"));
    for e in listed() {
        assert!(plan.runs_sim_effect(e), "{e:?}: {}", reason(&plan, Stage::Simulate, e.name()));
    }
}

#[test]
fn without_buoyancy_nothing_moves() {
    let text = PAPER_SCENE.replace("\"buoyancy\", ", "");
    let plan = plan_of(&text);
    assert!(!plan.runs_sim_effect(SimEffect::Advection));
    assert!(!plan.runs_sim_effect(SimEffect::ViscosityPressure));
    assert!(reason(&plan, Stage::Simulate, "advection").contains("velocity stays zero"));
}

/// The wind starts motion on its own (the lattice starts with the
/// profile's velocity), so advection runs without buoyancy.
#[test]
fn a_wind_alone_sets_the_air_in_motion() {
    let text = PAPER_SCENE
        .replace("\"buoyancy\", ", "\"wind\", ")
        .replace("top_humidity = 0.3", "top_humidity = 0.3\nwind = [[0.0, 5.0, 270.0]]");
    let plan = plan_of(&text);
    assert!(plan.runs_sim_effect(SimEffect::Wind));
    assert!(plan.runs_sim_effect(SimEffect::Advection));
    assert!(!plan.runs_sim_effect(SimEffect::Buoyancy));
    // The paper's effects alone run none of the new ones.
    let plan = plan_of(&PAPER_SCENE);
    assert!(!plan.runs_sim_effect(SimEffect::Wind));
    assert!(reason(&plan, Stage::Simulate, "wind").contains("not in simulation.effects"));
}

#[test]
fn lighting_effects_follow_the_scene() {
    assert!(plan_of(&PAPER_SCENE).runs(Stage::Light), "the default scene asks for SH grids");
    let plan = plan_of(&everything().replace("albedo = 0.99999", "albedo = 0.0"));
    assert!(!plan.runs_light_effect(LightEffect::ForwardScattering));
    assert!(reason(&plan, Stage::Light, "backward_scattering").contains("albedo is 0"));
    assert!(plan.runs_light_effect(LightEffect::DirectSun));
    let plan = plan_of(&everything().replace("albedo = 0.3", "albedo = 0.0"));
    assert!(!plan.runs_light_effect(LightEffect::Ground));
}

#[test]
fn an_input_file_replaces_the_simulation() {
    let text = with_outputs(
        "[input]\nvdb = \"in.vdb\"\n\n[[output.vdb]]\npath = \"out.vdb\"\ngrids = [\"density\"]\n",
    );
    let plan = plan_of(&text);
    assert!(plan.runs(Stage::Load));
    assert!(!plan.runs(Stage::Simulate));
    assert!(plan.stage(Stage::Simulate).reason.contains("input"));
    // Simulation-only grids cannot come from an input density.
    let bad = with_outputs(
        "[input]\nvdb = \"in.vdb\"\n\n[[output.vdb]]\npath = \"out.vdb\"\ngrids = [\"vapor\"]\n",
    );
    let e = make_plan(&Scene::parse(&bad, ".".into()).unwrap()).unwrap_err();
    assert!(e.to_string().contains("vapor"), "{e}");
}

#[test]
fn plan_command_prints_text_and_json() {
    let o = cumulus(&["plan"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("run  simulate") && text.contains("skip load"), "{text}");
    let o = cumulus(&["plan", "--json"]);
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j["stages"].as_array().unwrap().len(), Stage::ALL.len());
    assert_eq!(j["stages"][1]["stage"], "simulate");
    assert_eq!(j["stages"][1]["effects"].as_array().unwrap().len(), SimEffect::ALL.len());
}

#[test]
fn run_with_an_input_file_exports_its_density_and_a_report() {
    let dir = tempfile::tempdir().unwrap();
    let mut g = ScalarGrid::new([6, 5, 4], 10.0, [0.0, 0.0, 100.0]).unwrap();
    g.set(2, 2, 2, 0.75);
    g.set(3, 2, 1, 0.25);
    vdb::write(
        &dir.path().join("in.vdb"),
        &[NamedGrid::fog("smoke", g)],
        &Metadata::new(),
        &WriteOptions::default(),
    )
    .unwrap();
    let scene = with_outputs(
        "[input]\nvdb = \"in.vdb\"\ngrid = \"smoke\"\n\n[[output.vdb]]\npath = \"out.vdb\"\ngrids = [\"density\"]\n\n[output.report]\npath = \"report.json\"\n",
    );
    let scene_path = dir.path().join("scene.toml");
    std::fs::write(&scene_path, scene).unwrap();
    let o = cumulus(&["run", scene_path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let d = vdb::read_scalar(&dir.path().join("out.vdb"), "density", Region::Active).unwrap();
    assert_eq!(d.dims(), [2, 1, 2]);
    assert_eq!(d.origin(), [20.0, 20.0, 110.0]);
    assert_eq!(d.get(0, 0, 1), 0.75);
    let info = vdb::inspect(&dir.path().join("out.vdb"), false).unwrap();
    assert_eq!(info.metadata.get("scene"), Some(&grid::Meta::String("default".into())));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
    assert_eq!(report["times"][0]["stage"], "load");
}

#[test]
fn a_gltf_scene_alone_has_its_cloud_simulated() {
    // The glTF scene frames and places the clouds by their density: the plan makes one for it.
    let plan = plan_of(&with_outputs("[output.gltf]\npath = \"s.glb\"\n"));
    assert!(plan.runs(Stage::Simulate) && plan.runs(Stage::Export));
    assert!(!plan.runs(Stage::Light) && !plan.runs(Stage::Render));
    assert_eq!(plan.stage(Stage::Export).reason, "s.glb");
    let plan = plan_of(&with_outputs(""));
    assert!(!plan.runs(Stage::Export) && !plan.runs(Stage::Simulate));
    assert_eq!(plan.stage(Stage::Export).reason, "no [[output.vdb]], [[output.nvdb]] or [output.gltf]");
}

#[test]
fn a_scene_of_the_paper_effects_runs_none_of_the_new_ones() {
    // examples/single_cloud.toml lists only the paper's CML: `cumulus plan`
    // runs none of the effects beyond it, and no detail stage.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/examples/single_cloud.toml");
    let o = cumulus(&["plan", "--json", path]);
    assert!(o.status.success(), "{}", stderr(&o));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let stage =
        |name: &str| j["stages"].as_array().unwrap().iter().find(|s| s["stage"] == name).unwrap().clone();
    let sim = stage("simulate");
    assert_eq!(sim["run"], true, "{sim}");
    let runs =
        |e: &str| sim["effects"].as_array().unwrap().iter().find(|d| d["name"] == e).unwrap()["run"].clone();
    for paper in [
        "viscosity_pressure",
        "advection",
        "vapor_diffusion",
        "thermal_diffusion",
        "buoyancy",
        "phase_transition",
    ] {
        assert_eq!(runs(paper), true, "{paper}");
    }
    for new in ["wind", "vorticity_confinement", "pressure_projection"] {
        assert_eq!(runs(new), false, "{new} runs on the paper's scene");
    }
    assert_eq!(stage("detail")["run"], false);
    // The scene's settings of the new options are the paper's too.
    let s = Scene::load(std::path::Path::new(path)).unwrap();
    assert_eq!(
        s.simulation.effect.advection.advection_scheme,
        cumulus::scene::AdvectionScheme::SemiLagrangian
    );
    assert_eq!(s.simulation.effect.advection.advection_trace, cumulus::scene::AdvectionTrace::Euler);
    assert!(s.detail.is_none() && s.atmosphere.wind.is_empty());
}
