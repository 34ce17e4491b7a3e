//! The simulate stage end to end: effect selection, stability bounds, hard
//! cases, determinism across thread counts, and the written grids.

use crate::common;

use std::path::Path;

use common::*;
use cumulus::grid::{self, Meta};
use cumulus::scene::{Scene, SimEffect};
use cumulus::simulate::state::Edge;
use cumulus::simulate::{diffusion, Simulation};
use cumulus::vdb::{self, Region};

/// The default scene's physics on a small lattice (same world extent).
fn small_scene(extra: &str) -> String {
    let text = PAPER_SCENE
        .replace("size = [128, 128, 64]", "size = [32, 32, 16]")
        .replace("voxel_size = 50.0 ", "voxel_size = 200.0")
        .replace("origin = [-3175.0, -3175.0, 25.0]", "origin = [-3100.0, -3100.0, 100.0]");
    format!("{text}\n{extra}")
}

fn scene(text: &str) -> Scene {
    Scene::parse(text, ".".into()).unwrap()
}

#[test]
fn disabled_effects_never_run_and_vapour_diffusion_alone_is_exactly_diffusion() {
    let s = scene(&small_scene("").replace("bubbles = 14", "bubbles = 0"));
    let mut sim = Simulation::new(&s, &[SimEffect::VaporDiffusion]).unwrap();
    let mut expected = sim.state.vapor.clone();
    let report = sim.run(25, |_| Ok(())).unwrap();
    let mut spare = expected.clone();
    for _ in 0..25 {
        diffusion::diffuse(&expected, &mut spare, Edge::walls([32, 32, 16]), 0.05);
        std::mem::swap(&mut expected, &mut spare);
    }
    assert_eq!(sim.state.vapor, expected, "bit-identical to the operator alone");
    for e in &report.effects {
        let ran = e.effect == "vapor_diffusion";
        assert_eq!(e.runs, if ran { 25 } else { 0 }, "{}", e.effect);
        if !ran {
            assert_eq!(e.seconds, 0.0, "{} was timed", e.effect);
        }
    }
    assert!(sim.state.water.iter().all(|w| *w == 0.0));
    assert!(sim.state.velocity.iter().all(|v| *v == [0.0; 3]));
}

#[test]
fn the_default_physics_grows_a_cloud_with_a_flat_base() {
    let s = scene(&small_scene(""));
    let mut sim = Simulation::new(&s, &s.simulation.effects).unwrap();
    let report = sim.run(300, |_| Ok(())).unwrap();
    assert!(report.max_cloud_water > 0.5, "a cloud formed: {}", report.max_cloud_water);
    // The base: where air rises from the ground, the lowest cloudy cell of
    // each column lies at the condensation level, the same for all columns
    // within a layer. (Columns whose cloud starts higher are where the cloud
    // spreads under the inversion: an overhang, not the base.)
    let d = sim.density();
    let inversion_layer =
        ((s.atmosphere.inversion_height - s.lattice.origin[2]) / s.lattice.voxel_size) as usize;
    let [nx, ny, nz] = d.dims();
    let mut bases = Vec::new();
    for y in 0..ny {
        for x in 0..nx {
            match (0..nz).find(|&z| d.get(x, y, z) > 0.01) {
                Some(z) if z < inversion_layer => bases.push(z),
                _ => {}
            }
        }
    }
    bases.sort();
    assert!(bases.len() > 10, "cloudy columns: {}", bases.len());
    let median = bases[bases.len() / 2];
    assert!(median >= 1, "the base is above the ground");
    let near = bases.iter().filter(|&&z| z.abs_diff(median) <= 1).count();
    assert!(near * 10 >= bases.len() * 8, "80% of the base within one layer of the median: {bases:?}");
}

#[test]
fn thousands_of_steps_stay_finite_and_within_the_water_budget() {
    let s = scene(&small_scene(""));
    let mut sim = Simulation::new(&s, &s.simulation.effects).unwrap();
    let r = sim.run(5000, |_| Ok(())).unwrap();
    let budget = r.water_initial + r.water_injected;
    assert!((r.water_final - budget).abs() <= 1e-4 * budget, "{} vs budget {budget}", r.water_final);
    assert!(sim.state.theta.iter().all(|t| t.is_finite() && (-80.0..80.0).contains(t)));
    assert!(sim.state.water.iter().all(|w| *w >= 0.0) && sim.state.vapor.iter().all(|w| *w >= 0.0));
}

#[test]
fn hard_lattices_and_atmospheres_stay_finite() {
    for (size, atmosphere) in [
        ("[1, 1, 40]", ""),
        ("[13, 7, 11]", ""),
        ("[2, 2, 1]", ""),
        ("[16, 16, 16]", "[atmosphere]\nground_humidity = 0.0\ntop_humidity = 0.0\n"),
        ("[16, 16, 16]", "[atmosphere]\nground_humidity = 1.0\ntop_humidity = 1.0\n"),
    ] {
        let mut text = small_scene("").replace("size = [32, 32, 16]", &format!("size = {size}"));
        if !atmosphere.is_empty() {
            // Replace the default scene's [atmosphere] block.
            let start = text.find("[atmosphere]").unwrap();
            let end = text[start..].find("\n\n").unwrap() + start;
            text.replace_range(start..end, atmosphere.trim_end());
        }
        if atmosphere.contains("humidity = 0.0") {
            text = text.replace("vapor = 0.2 ", "vapor = 0.0 ");
        }
        let s = scene(&text);
        let mut sim = Simulation::new(&s, &s.simulation.effects).unwrap();
        let r = sim.run(200, |_| Ok(())).unwrap_or_else(|e| panic!("{size} {atmosphere}: {e:#}"));
        assert!(
            (r.water_final - r.water_initial - r.water_injected).abs()
                <= 1e-3 * (r.water_initial + r.water_injected).max(1.0)
        );
        if atmosphere.contains("humidity = 0.0") {
            assert_eq!(r.max_cloud_water, 0.0, "no vapour, no cloud");
        }
    }
}

#[test]
fn coefficients_at_their_bounds_run_and_past_them_are_refused() {
    let bound = cumulus::scene::stability::max_stable_pressure(0.2);
    let at = small_scene("").replace("pressure = 0.1 ", &format!("pressure = {bound}"));
    let at = at
        .replace("vapor_diffusion = 0.05", "vapor_diffusion = 1.0")
        .replace("thermal_diffusion = 0.05", "thermal_diffusion = 1.0");
    let at = scene(&at);
    let mut sim = Simulation::new(&at, &at.simulation.effects).unwrap();
    sim.run(100, |_| Ok(())).unwrap();

    let dir = tempfile::tempdir().unwrap();
    for (from, to, key) in [
        ("pressure = 0.1 ", format!("pressure = {}", bound * 1.01), "simulation.pressure"),
        ("vapor_diffusion = 0.05", "vapor_diffusion = 1.01".to_string(), "simulation.vapor_diffusion"),
        ("thermal_diffusion = 0.05", "thermal_diffusion = -0.1".to_string(), "simulation.thermal_diffusion"),
        ("viscosity = 0.2", "viscosity = 1.2".to_string(), "simulation.viscosity"),
        ("phase_rate = 0.5", "phase_rate = 1.5".to_string(), "simulation.phase_rate"),
    ] {
        let path = dir.path().join("past.toml");
        std::fs::write(&path, small_scene("").replace(from, &to)).unwrap();
        let o = cumulus(&["plan", path.to_str().unwrap()]);
        assert_clean_failure(&o, &[key, "line"]);
    }
    // Diffusion past 1 runs in reported sub-steps when the scene allows it.
    let sub = small_scene("")
        .replace("vapor_diffusion = 0.05", "vapor_diffusion = 2.5")
        .replace("step_seconds", "substeps = true\nstep_seconds");
    let sub = scene(&sub);
    let mut sim = Simulation::new(&sub, &sub.simulation.effects).unwrap();
    let r = sim.run(20, |_| Ok(())).unwrap();
    let vd = r.effects.iter().find(|e| e.effect == "vapor_diffusion").unwrap();
    assert_eq!(vd.substeps, 3);
}

fn run_scene(dir: &Path, text: &str, threads: &str) -> std::process::Output {
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    std::process::Command::new(env!("CARGO_BIN_EXE_cumulus"))
        .args(["run", path.to_str().unwrap()])
        .env("RAYON_NUM_THREADS", threads)
        .output()
        .unwrap()
}

#[test]
fn one_and_two_threads_write_identical_grids_and_frames() {
    let outputs = "[[output.vdb]]\npath = \"all.vdb\"\ngrids = [\"density\", \"vapor\", \"temperature\", \"velocity\"]\n";
    let text = small_scene(outputs)
        .replace("steps = 300", "steps = 60")
        .replace("step_seconds", "write_every = 20\nstep_seconds");
    let mut grids = Vec::new();
    for threads in ["1", "2"] {
        let dir = tempfile::tempdir().unwrap();
        let o = run_scene(dir.path(), &text, threads);
        assert!(o.status.success(), "{}", stderr(&o));
        let files = files_in(dir.path());
        for f in ["all_0001.vdb", "all_0002.vdb", "all_0003.vdb", "all.vdb", "cumulus_default.vdb"] {
            assert!(files.contains(&f.to_string()), "{f} in {files:?}");
        }
        let path = dir.path().join("all.vdb");
        let info = vdb::inspect(&path, false).unwrap();
        assert_eq!(info.metadata.get("step"), Some(&Meta::Int(60)));
        assert_eq!(info.metadata.get("seed"), Some(&Meta::Int(7)));
        let g: Vec<_> = ["density", "vapor", "temperature", "velocity"]
            .iter()
            .map(|n| vdb::read_grid(&path, n, Region::Bounds([0; 3], [31, 31, 15])).unwrap())
            .collect();
        grids.push(g);
    }
    assert_eq!(grids[0], grids[1], "bit-identical for 1 and 2 threads");
    let vel = &grids[0][3];
    assert!(matches!(vel.data, grid::GridData::Vector(_)));
}

#[test]
fn a_height_map_terrain_drives_the_sources() {
    let dir = tempfile::tempdir().unwrap();
    // A ridge along y: high in the middle of x.
    let img = image::GrayImage::from_fn(32, 32, |x, _| {
        image::Luma([255 - (x as i32 - 16).unsigned_abs() as u8 * 15])
    });
    img.save(dir.path().join("ridge.png")).unwrap();
    let text =
        small_scene("[terrain]\npath = \"ridge.png\"\nscale = 600.0\n").replace("steps = 300", "steps = 40");
    let path = dir.path().join("scene.toml");
    std::fs::write(&path, &text).unwrap();
    let s = Scene::load(&path).unwrap();
    let mut sim = Simulation::new(&s, &s.simulation.effects).unwrap();
    assert!(sim.run(40, |_| Ok(())).unwrap().water_injected > 0.0);
    // With no effect running, the state shows where the sources put heat:
    // on the ridge (and at the layer above it), not in the valleys.
    let mut sim = Simulation::new(&s, &[]).unwrap();
    sim.run(40, |_| Ok(())).unwrap();
    let excess = |x: usize| -> f32 {
        (0..32)
            .flat_map(|y| (0..16).map(move |z| (y, z)))
            .map(|(y, z)| sim.state.theta[x + 32 * (y + 32 * z)] - sim.profile.theta[z])
            .sum()
    };
    let (edges, ridge) =
        (excess(0) + excess(1) + excess(30) + excess(31), excess(15) + excess(16) + excess(17) + excess(14));
    assert!(ridge > 3.0 * edges && ridge > 0.0, "ridge {ridge} vs edges {edges}");
    let top = (((600.0 - 100.0) / 200.0) as usize).max(1);
    let warm_layer = (0..16).max_by(|a, b| {
        let sum =
            |z: usize| (0..1024).map(|c| sim.state.theta[c + 1024 * z] - sim.profile.theta[z]).sum::<f32>();
        sum(*a).total_cmp(&sum(*b))
    });
    assert!(warm_layer.unwrap() >= top, "heat enters above the terrain, layer {warm_layer:?}");

    std::fs::remove_file(dir.path().join("ridge.png")).unwrap();
    let o = cumulus(&["run", path.to_str().unwrap()]);
    assert_clean_failure(&o, &["ridge.png"]);
}

#[test]
fn several_clouds_are_placed_in_world_space_each_in_its_own_file() {
    let dir = tempfile::tempdir().unwrap();
    let clouds = "[[clouds]]\nname = \"west\"\norigin = [-9000.0, 0.0, 100.0]\nseed = 1\n\n\
                  [[clouds]]\nname = \"east\"\norigin = [5000.0, 2000.0, 100.0]\nseed = 2\nsize = [24, 20, 16]\n";
    let text = small_scene(clouds).replace("steps = 300", "steps = 120");
    let o = run_scene(dir.path(), &text, "2");
    assert!(o.status.success(), "{}", stderr(&o));
    let west = dir.path().join("cumulus_default_west.vdb");
    let east = dir.path().join("cumulus_default_east.vdb");
    let (w, e) = (vdb::inspect(&west, false).unwrap(), vdb::inspect(&east, false).unwrap());
    assert_eq!(w.grids[0].translation(), [-9000.0, 0.0, 100.0]);
    assert_eq!(e.grids[0].translation(), [5000.0, 2000.0, 100.0]);
    assert_eq!(e.metadata.get("lattice_size"), Some(&Meta::Vec3([24.0, 20.0, 16.0])));
    assert_eq!(w.metadata.get("seed"), Some(&Meta::Int(1)));
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("cumulus_default.json")).unwrap()).unwrap();
    // One unit per cloud, each simulating its own.
    let clouds: Vec<&serde_json::Value> =
        report["units"].as_array().unwrap().iter().filter(|u| u["unit"]["kind"] == "cloud").collect();
    assert_eq!(clouds.len(), 2);
    assert!(clouds.iter().all(|u| u["run"]["simulation"].as_array().unwrap().len() == 1));
    assert!(!dir.path().join("cumulus_default.vdb").exists());
}

#[test]
fn walls_on_every_face_let_nothing_through() {
    let s = scene(&small_scene(""));
    let mut sim = Simulation::new(&s, &s.simulation.effects).unwrap();
    let r = sim.run(150, |_| Ok(())).unwrap();
    let [nx, ny, nz] = [32, 32, 16];
    let v = |x: usize, y: usize, z: usize| sim.state.velocity[x + nx * (y + ny * z)];
    let mut moving = 0.0f32;
    for z in 0..nz {
        for y in 0..ny {
            for x in 0..nx {
                let c = v(x, y, z);
                moving = moving.max(c[2].abs());
                // Normal velocity is zero on the sides, the ground and the top.
                if x == 0 || x == nx - 1 {
                    assert_eq!(c[0], 0.0, "x wall at ({x}, {y}, {z})");
                }
                if y == 0 || y == ny - 1 {
                    assert_eq!(c[1], 0.0, "y wall at ({x}, {y}, {z})");
                }
                if z == 0 || z == nz - 1 {
                    assert_eq!(c[2], 0.0, "ground or top at ({x}, {y}, {z})");
                }
            }
        }
    }
    assert!(moving > 0.05, "the air moves inside: {moving}");
    // Zero flux of water through the walls: only the sources change the total.
    let budget = r.water_initial + r.water_injected;
    assert!((r.water_final - budget).abs() <= 1e-5 * budget);
}

#[test]
fn simulate_command_runs_only_the_simulation() {
    let dir = tempfile::tempdir().unwrap();
    let outputs = "[[output.vdb]]\npath = \"lit.vdb\"\ngrids = [\"density\", \"sh\"]\n\n[[output.preview]]\npath = \"p.png\"\n";
    let text = small_scene(outputs).replace("steps = 300", "steps = 30");
    let path = dir.path().join("scene.toml");
    std::fs::write(&path, &text).unwrap();
    // `run` lights the cloud and renders the preview...
    let o = cumulus(&["run", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(dir.path().join("p.png").exists());
    let info = vdb::inspect(&dir.path().join("lit.vdb"), false).unwrap();
    assert!(info.grids.iter().any(|g| g.name == "sh_0"));
    std::fs::remove_file(dir.path().join("p.png")).unwrap();
    // ...`simulate` drops those outputs and writes the simulation's grids.
    let o = cumulus(&["simulate", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let info = vdb::inspect(&dir.path().join("lit.vdb"), false).unwrap();
    assert_eq!(info.grids.iter().map(|g| g.name.as_str()).collect::<Vec<_>>(), ["density"]);
    assert!(!dir.path().join("p.png").exists());
}

#[test]
fn every_command_has_help() {
    for cmd in [
        "run",
        "simulate",
        "plan",
        "scene",
        "info",
        "convert",
        "light",
        "light-accuracy",
        "render",
        "compare",
        "shape",
        "pack",
    ] {
        let o = cumulus(&[cmd, "--help"]);
        assert!(o.status.success() && stdout(&o).contains("Usage"), "{cmd}: {}", stderr(&o));
    }
    // Each lists only its own flags, and every positional argument says what it is.
    for (cmd, own, not) in
        [("run", "--shard", "--units"), ("simulate", "--unit ", "--units"), ("plan", "--units", "--shard")]
    {
        let help = stdout(&cumulus(&[cmd, "--help"]));
        let lists = |flag: &str| help.lines().any(|l| l.trim_start().starts_with(flag));
        assert!(lists(own) && !lists(not), "{cmd} --help:\n{help}");
    }
    let info = stdout(&cumulus(&["info", "--help"]));
    let described =
        info.split("<FILES>...").nth(2).is_some_and(|after| after.trim_start().starts_with(".vdb files"));
    assert!(described, "info --help:\n{info}");
}

/// `small_scene` with the turbulent ground and a westerly wind that grows
/// with height (0 at the ground, `top` m/s at 3 km).
fn windy_scene(top: f64) -> String {
    small_scene("")
        .replacen("\"buoyancy\", ", "\"buoyancy\", \"wind\", ", 1)
        .replacen(
            "top_humidity = 0.3",
            &format!("top_humidity = 0.3\nwind = [[0.0, 0.0, 270.0], [3000.0, {top:?}, 270.0]]"),
            1,
        )
        .replacen(
            "[sources]",
            "[sources]\nnoise = 0.6\nnoise_scale = 800.0\nnoise_octaves = 3\nnoise_speed = 2.0\n\
             perturbation = 0.3\nboundary_layer = 500.0\nradius_spread = 0.4\nstrength_spread = 0.4",
            1,
        )
}

#[test]
fn a_turbulent_ground_and_a_wind_repeat_bit_for_bit_for_1_and_2_threads() {
    let s = scene(&windy_scene(4.0));
    let run = |threads: usize, seed: u64| {
        let mut s = s.clone();
        s.lattice.seed = seed;
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut sim = Simulation::new(&s, &s.simulation.effects).unwrap();
            let r = sim.run(60, |_| Ok(())).unwrap();
            let budget = r.water_initial + r.water_injected;
            assert!((r.water_final - budget).abs() <= 1e-4 * budget, "{} vs {budget}", r.water_final);
            sim.state
        })
    };
    let one = run(1, 7);
    assert!(one == run(2, 7), "bit-identical for 1 and 2 threads");
    assert!(one != run(2, 8), "another seed, another ground");
}

/// A wind that grows with height carries the cloud downwind (+x for a wind
/// from 270°), and the layers' mean flow follows the profile.
#[test]
fn a_westerly_wind_carries_the_cloud_east() {
    let centroid_x = |text: &str| {
        let s = scene(text);
        let mut sim = Simulation::new(&s, &s.simulation.effects).unwrap();
        sim.run(300, |_| Ok(())).unwrap();
        let [nx, ny, nz] = [32, 32, 16];
        let (mut sum, mut mass) = (0.0f64, 0.0f64);
        for n in 0..nx * ny * nz {
            sum += (n % nx) as f64 * sim.state.water[n] as f64;
            mass += sim.state.water[n] as f64;
        }
        assert!(mass > 1.0, "a cloud formed");
        // Upper layers' mean eastward flow, m/s (cells/step × 200 m / 5 s).
        let upper = (10..14)
            .map(|z| {
                let layer = &sim.state.velocity[z * nx * ny..(z + 1) * nx * ny];
                layer.iter().map(|v| v[0] as f64).sum::<f64>() / (nx * ny) as f64 * 40.0
            })
            .sum::<f64>()
            / 4.0;
        (sum / mass, upper)
    };
    let (calm, calm_flow) = centroid_x(&windy_scene(0.0));
    let (windy, windy_flow) = centroid_x(&windy_scene(2.0));
    assert!(calm_flow.abs() < 0.2, "no mean flow without wind: {calm_flow} m/s");
    // The profile gives 1.4–1.9 m/s there; the walls (zero normal velocity)
    // and advection hold the mean somewhat below it.
    assert!(windy_flow > 0.5 && windy_flow < 2.0, "upper-layer mean flow {windy_flow} m/s");
    assert!(windy > calm + 1.0, "cloud centroid x {windy} vs {calm} without wind");
}

#[test]
fn wind_rows_and_ground_keys_are_checked_with_the_key_named() {
    let dir = tempfile::tempdir().unwrap();
    let base = windy_scene(4.0);
    let bad_rows = [
        ("[[0.0, 0.0, 270.0], [3000.0, 4.0, 270.0]]", "[[0.0, 0.0, 270.0], [0.0, 4.0, 270.0]]", "row 1"),
        ("[[0.0, 0.0, 270.0], [3000.0, 4.0, 270.0]]", "[[0.0, -1.0, 270.0]]", "row 0"),
        ("[[0.0, 0.0, 270.0], [3000.0, 4.0, 270.0]]", "[[0.0, 1.0, 400.0]]", "direction"),
        ("[[0.0, 0.0, 270.0], [3000.0, 4.0, 270.0]]", "[[nan, 1.0, 40.0]]", "height"),
    ];
    for (from, to, why) in bad_rows {
        let path = dir.path().join("s.toml");
        std::fs::write(&path, base.replace(from, to)).unwrap();
        assert_clean_failure(
            &cumulus(&["plan", path.to_str().unwrap()]),
            &["key atmosphere.wind", why, "line"],
        );
    }
    for (from, to, key) in [
        ("wind = [[0.0, 0.0, 270.0], [3000.0, 4.0, 270.0]]", "", "key simulation.effects"),
        ("noise_octaves = 3", "noise_octaves = 9", "key sources.noise_octaves"),
        ("radius_spread = 0.4", "radius_spread = 3.5", "key sources.radius_spread"),
        ("noise_scale = 800.0", "noise_scale = 0.0", "key sources.noise_scale"),
        ("noise = 0.6", "noise = -0.1", "key sources.noise"),
        ("[simulation]", "[simulation]\nwind_relaxation = 1.5", "key simulation.wind_relaxation"),
    ] {
        let path = dir.path().join("s.toml");
        std::fs::write(&path, base.replacen(from, to, 1)).unwrap();
        assert_clean_failure(&cumulus(&["plan", path.to_str().unwrap()]), &[key]);
    }
}
/// The default physics with the pressure projection and the given sides.
fn projected_scene(boundaries: &str, extra: &str) -> String {
    small_scene(extra)
        .replace("\"phase_transition\"]", "\"phase_transition\", \"pressure_projection\"]")
        .replace("step_seconds", &format!("boundaries = \"{boundaries}\"\nstep_seconds"))
}

#[test]
fn the_projection_keeps_every_step_divergence_free_on_any_thread_count() {
    let outputs = "[[output.vdb]]\npath = \"all.vdb\"\ngrids = [\"density\", \"vapor\", \"temperature\", \"velocity\"]\n";
    for boundaries in ["walls", "periodic", "open"] {
        let text = projected_scene(boundaries, outputs).replace("steps = 300", "steps = 60");
        let mut runs = Vec::new();
        for threads in ["1", "2"] {
            let dir = tempfile::tempdir().unwrap();
            let o = run_scene(dir.path(), &text, threads);
            assert!(o.status.success(), "{}", stderr(&o));
            let path = dir.path().join("all.vdb");
            let g: Vec<_> = ["density", "vapor", "temperature", "velocity"]
                .iter()
                .map(|n| vdb::read_grid(&path, n, Region::Bounds([0; 3], [31, 31, 15])).unwrap())
                .collect();
            let report: serde_json::Value =
                serde_json::from_slice(&std::fs::read(dir.path().join("cumulus_default.json")).unwrap())
                    .unwrap();
            runs.push((g, report["simulation"][0]["projection"].clone()));
        }
        assert_eq!(runs[0].0, runs[1].0, "{boundaries}: bit-identical for 1 and 2 threads");
        let p = &runs[0].1;
        assert_eq!(p["boundaries"], boundaries);
        assert_eq!(p["steps"], 60);
        let worst = p["worst"]["divergence"].as_f64().unwrap();
        assert!(worst <= 1e-3, "{boundaries}: max |div v| after projection {worst}");
        assert!(p["worst"]["divergence_before"].as_f64().unwrap() > 10.0 * worst, "{p}");
        assert!(p["last"]["iterations"].as_u64().unwrap() >= 1, "{p}");
    }
}

#[test]
fn the_projection_makes_sinking_air_beside_the_updrafts() {
    // The CML's k_p·∇(∇·v) only spreads divergence: nearly all air that
    // rises through a layer is new. The projection makes it come down
    // beside the updraft: net upward flux ÷ gross falls.
    let ratio = |text: &str| {
        let s = scene(text);
        let effects = s.simulation.effects.clone();
        let mut sim = Simulation::new(&s, &effects).unwrap();
        sim.run(120, |_| Ok(())).unwrap();
        let [nx, ny, nz] = [32, 32, 16];
        (1..nz - 1)
            .map(|z| {
                let (mut net, mut gross) = (0.0f64, 0.0f64);
                for c in 0..nx * ny {
                    let w = sim.state.velocity[c + nx * ny * z][2] as f64;
                    net += w;
                    gross += w.max(0.0);
                }
                if gross > 0.0 {
                    net / gross
                } else {
                    0.0
                }
            })
            .fold(0.0f64, f64::max)
    };
    let paper = ratio(&small_scene(""));
    let projected = ratio(&projected_scene("walls", ""));
    println!("largest net/gross upward flux over the layers: CML {paper:.3}, projected {projected:.3}");
    assert!(paper > 0.5 && projected < 0.05, "CML {paper}, projected {projected}");
}

#[test]
fn the_projection_keeps_hard_cases_finite() {
    for boundaries in ["walls", "periodic", "open"] {
        for (size, extra) in [
            ("[1, 1, 40]", ""),
            ("[13, 7, 11]", ""),
            ("[2, 2, 1]", ""),
            ("[4, 4, 4]", ""),
            ("[16, 16, 16]", "zero viscosity"),
            ("[16, 16, 16]", "saturated"),
        ] {
            let mut text =
                projected_scene(boundaries, "").replace("size = [32, 32, 16]", &format!("size = {size}"));
            if extra == "zero viscosity" {
                text = text
                    .replace("viscosity = 0.2", "viscosity = 0.0")
                    .replace("pressure = 0.1 ", "pressure = 0.0 ");
            }
            if extra == "saturated" {
                text = text
                    .replace("ground_humidity = 0.8", "ground_humidity = 1.0")
                    .replace("top_humidity = 0.3", "top_humidity = 1.0");
            }
            let s = scene(&text);
            let mut sim = Simulation::new(&s, &s.simulation.effects).unwrap();
            let r = sim.run(150, |_| Ok(())).unwrap_or_else(|e| panic!("{boundaries} {size} {extra}: {e:#}"));
            let p = r.projection.expect("the projection ran");
            assert!(p.worst.divergence <= 1e-3, "{boundaries} {size} {extra}: {p:?}");
            let budget = r.water_initial + r.water_injected;
            assert!((r.water_final - budget).abs() <= 1e-3 * budget.max(1.0), "{boundaries} {size} {extra}");
        }
    }
}

#[test]
fn projection_settings_out_of_range_are_refused_and_the_paper_scene_runs_none_of_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("s.toml");
    for (setting, key) in [
        ("projection_tolerance = 0.0", "simulation.projection_tolerance"),
        ("projection_tolerance = 1.5", "simulation.projection_tolerance"),
        ("projection_iterations = 0", "simulation.projection_iterations"),
        ("projection_iterations = 5000", "simulation.projection_iterations"),
        ("boundaries = \"sideways\"", "boundaries"),
    ] {
        let text = projected_scene("walls", "").replace("step_seconds", &format!("{setting}\nstep_seconds"));
        let text = text.replace(
            "boundaries = \"walls\"\n",
            if key == "boundaries" { "" } else { "boundaries = \"walls\"\n" },
        );
        std::fs::write(&path, text).unwrap();
        let o = cumulus(&["plan", path.to_str().unwrap()]);
        assert_clean_failure(&o, &[key]);
    }
    std::fs::write(&path, small_scene("")).unwrap();
    let o = cumulus(&["plan", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let line = stdout(&o).lines().find(|l| l.contains("pressure_projection")).unwrap().to_string();
    assert!(line.contains("skip") && line.contains("not in simulation.effects"), "{line}");
}

/// `small_scene` with every effect beyond the paper's: MacCormack advection,
/// vorticity confinement at `eps`, the projection, periodic sides, a wind
/// and the turbulent ground.
fn everything_new(eps: f64) -> String {
    windy_scene(2.0)
        .replace(
            "\"phase_transition\"]",
            "\"phase_transition\", \"vorticity_confinement\", \"pressure_projection\"]",
        )
        .replace(
            "step_seconds",
            &format!("boundaries = \"periodic\"\nadvection_scheme = \"maccormack\"\nvorticity = {eps:?}\nstep_seconds"),
        )
}

#[test]
fn confinement_and_maccormack_keep_the_hard_cases_finite_and_water_conserved() {
    for (case, size) in [
        ("the strongest stable confinement", "[16, 16, 16]"),
        ("strong buoyancy", "[16, 16, 16]"),
        ("a 4^3 lattice", "[4, 4, 4]"),
        ("saturated air everywhere", "[16, 16, 16]"),
        ("zero viscosity", "[16, 16, 16]"),
    ] {
        let mut text = everything_new(cumulus::scene::MAX_VORTICITY)
            .replace("size = [32, 32, 16]", &format!("size = {size}"));
        match case {
            "strong buoyancy" => text = text.replace("buoyancy = 0.02 ", "buoyancy = 0.5 "),
            "saturated air everywhere" => {
                text = text
                    .replace("ground_humidity = 0.8", "ground_humidity = 1.0")
                    .replace("top_humidity = 0.3", "top_humidity = 1.0")
            }
            "zero viscosity" => {
                text = text
                    .replace("viscosity = 0.2", "viscosity = 0.0")
                    .replace("pressure = 0.1 ", "pressure = 0.0 ")
            }
            _ => {}
        }
        let s = scene(&text);
        assert!(s.simulation.effects.contains(&SimEffect::VorticityConfinement), "{case}");
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut sim = Simulation::new(&s, &s.simulation.effects).unwrap();
                let r = sim.run(150, |_| Ok(())).unwrap_or_else(|e| panic!("{case}: {e:#}"));
                (r, sim.state)
            })
        };
        let (r, one) = run(1);
        assert!(
            one.velocity
                .iter()
                .flatten()
                .chain(&one.theta)
                .chain(&one.vapor)
                .chain(&one.water)
                .all(|v| v.is_finite()),
            "{case}: a cell is not finite"
        );
        assert!(one.water.iter().chain(&one.vapor).all(|w| *w >= 0.0), "{case}: negative water");
        let budget = r.water_initial + r.water_injected;
        assert!(
            (r.water_final - budget).abs() <= 1e-3 * budget.max(1.0),
            "{case}: water {} of {budget}",
            r.water_final
        );
        assert!(r.projection.expect("the projection ran").worst.divergence <= 1e-3, "{case}");
        assert!(one == run(2).1, "{case}: 1 and 2 threads differ");
    }
}

/// A scene's `[[output.nvdb]]` writes NanoVDB (an 8-bit density here) that
/// NanoVDB's own validator passes, and an `[[output.vdb]]` with `up = "y"`
/// and `units = "cm"` writes the density turned and in centimetres, with
/// the frame recorded for the way back.
#[test]
fn scene_outputs_write_nanovdb_and_other_axes_and_units() {
    let dir = tempfile::tempdir().unwrap();
    let outputs = "[[output.nvdb]]\npath = \"cloud.nvdb\"\ngrids = [\"density\", \"sh\"]\nvalues = \"fp16\"\n\
                   grid_values = { density = \"fp8\" }\n\n\
                   [[output.vdb]]\npath = \"houdini.vdb\"\ngrids = [\"density\"]\nup = \"y\"\nunits = \"cm\"\n";
    let text = small_scene(outputs).replace("steps = 300", "steps = 30");
    let path = dir.path().join("scene.toml");
    std::fs::write(&path, &text).unwrap();
    let o = cumulus(&["run", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let nvdb = dir.path().join("cloud.nvdb");
    let validated = common::run_tool("nanovdb_validate", &["-v", nvdb.to_str().unwrap()]);
    assert!(
        validated.contains("\"density\": passed") && validated.contains("\"sh_0\": passed"),
        "{validated}"
    );
    let printed = common::run_tool("nanovdb_print", &[nvdb.to_str().unwrap()]);
    let type_of = |name: &str| {
        printed
            .lines()
            .find(|l| l.split_whitespace().nth(1) == Some(name))
            .and_then(|l| l.split_whitespace().nth(2))
    };
    assert_eq!((type_of("density"), type_of("sh_0")), (Some("Float8"), Some("Float16")), "{printed}");

    let (cumulus_file, houdini) = (dir.path().join("cumulus_default.vdb"), dir.path().join("houdini.vdb"));
    let (a, b) = (vdb::inspect(&cumulus_file, false).unwrap(), vdb::inspect(&houdini, false).unwrap());
    assert_eq!(b.metadata.get("cumulus_up"), Some(&grid::Meta::String("y".into())));
    let (ga, gb) = (&a.grids[0], &b.grids[0]);
    assert!((gb.voxel_size[0] - 100.0 * ga.voxel_size[0]).abs() < 1e-9);
    let size = |g: &vdb::GridInfo| g.bbox.map(|(lo, hi)| [0, 1, 2].map(|i| hi[i] - lo[i]));
    let (sa, sb) = (size(ga).unwrap(), size(gb).unwrap());
    assert_eq!([sb[0], sb[1], sb[2]], [sa[0], sa[2], sa[1]], "z is the file's y");
}
