//! Scenes with hostile numbers and output paths: every one is refused by
//! `cumulus plan` with the key named, or runs; none panics or aborts.

use crate::common;

use std::path::Path;

use common::{assert_clean_failure, cumulus, files_in, small_default_scene, stderr};
use cumulus::plan::make_plan;
use cumulus::scene::Scene;

const FLOATS: [&str; 7] = ["nan", "inf", "-inf", "0.0", "-0.0", "1e308", "1e-308"];
const INTEGERS: [&str; 4] = ["0", "-1", "1000000000", "9223372036854775807"];

/// The default scene on an 8³ lattice, 2 steps, 1 band, 6 directions and
/// a 16×8 image: a run takes milliseconds.
fn tiny_scene() -> String {
    small_default_scene([8, 8, 8], 50.0, 2, 1, [16, 8]).replace("directions = 64", "directions = 6")
}

/// Every variant of `scene` with one number (a scalar or one element of an
/// array of numbers) replaced by a hostile value: (what, scene text).
fn variants(scene: &str) -> Vec<(String, String)> {
    let lines: Vec<&str> = scene.lines().collect();
    let number = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_digit() || "+-.eE".contains(c));
    let mut out = Vec::new();
    let mut table = String::new();
    for (n, line) in lines.iter().enumerate() {
        if line.starts_with('[') {
            table = line.trim_matches(|c| c == '[' || c == ']').to_string();
            continue;
        }
        let Some((key, rest)) = line.split_once('=') else { continue };
        let (key, rest) = (key.trim(), rest.trim());
        let (value, comment) = match rest.find('#') {
            Some(i) => (rest[..i].trim(), &rest[i..]),
            None => (rest, ""),
        };
        let elements: Vec<&str> = if value.starts_with('[') {
            value.trim_matches(|c| c == '[' || c == ']').split(',').map(str::trim).collect()
        } else {
            vec![value]
        };
        if !elements.iter().all(|e| number(e)) {
            continue;
        }
        for (i, e) in elements.iter().enumerate() {
            let hostile: &[&str] = if e.contains(['.', 'e']) { &FLOATS } else { &INTEGERS };
            for v in hostile {
                let mut el = elements.clone();
                el[i] = v;
                let new = if value.starts_with('[') { format!("[{}]", el.join(", ")) } else { v.to_string() };
                let mut text: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
                text[n] = format!("{key} = {new} {comment}");
                let what = if value.starts_with('[') {
                    format!("{table}.{key}[{i}] = {v}")
                } else {
                    format!("{table}.{key} = {v}")
                };
                out.push((what, text.join("\n")));
            }
        }
    }
    out
}

/// Plans and runs a scene in `dir` (its outputs go there), in this process:
/// a panic, even in a worker thread, is caught and reported as one.
fn plan_and_run(text: &str, dir: &Path) -> Result<(), String> {
    let text = text.to_string();
    let dir = dir.to_path_buf();
    let outcome = std::panic::catch_unwind(move || -> anyhow::Result<()> {
        let scene = Scene::parse(&text, dir)?;
        let plan = make_plan(&scene)?;
        cumulus::pipeline::run(&scene, plan)?;
        Ok(())
    });
    match outcome {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => Err(format!("{e:#}")),
        Err(_) => Err("PANIC".into()),
    }
}

/// [`tiny_scene`] with the numeric keys the default scene leaves at their
/// defaults spelled out, so that they are tried too.
fn tiny_scene_with_every_key() -> String {
    let mut text = tiny_scene();
    // Every effect and option beyond the paper's CML (the scene this is cut
    // down from lists only the paper's).
    text =
        text.replacen("\"buoyancy\", ", "\"boundary_layer_mixing\", \"buoyancy\", \"wind\", ", 1).replacen(
            "\"phase_transition\"]",
            "\"phase_transition\", \"vorticity_confinement\", \"pressure_projection\"]",
            1,
        );
    for (table, keys) in [
        (
            "[simulation]",
            "write_every = 1\nwind_relaxation = 0.02\nvorticity = 0.3\nprojection_tolerance = 1e-4\n\
             projection_iterations = 50\nboundaries = \"periodic\"\nadvection_scheme = \"maccormack\"\n\
             boundary_layer_mixing = 0.5",
        ),
        (
            "[atmosphere]",
            "units_per_km = 1000.0\ndry_lapse_rate = 9.8\nwind = [[0.0, 5.0, 270.0], [1000.0, 10.0, 250.0]]",
        ),
        (
            "[sources]",
            "noise = 0.5\nnoise_scale = 800.0\nnoise_octaves = 3\nnoise_speed = 1.0\nperturbation = 0.3\n\
             boundary_layer = 500.0\nradius_spread = 0.3\nstrength_spread = 0.3",
        ),
        ("[lighting]", "max_iterations = 200\nthreshold = 1e-4"),
        ("[camera]", "width = 4000.0\ncentre = [0.0, 0.0, 200.0]"),
        ("[render]", "cue_strength = 0.5"),
    ] {
        assert!(text.contains(table), "{table}");
        text = text.replacen(table, &format!("{table}\n{keys}"), 1);
    }
    text.replacen(
        "[lighting]",
        "[detail]\nrefine = 2\nbillow = 0.6\nwisp = 0.4\nscale = 1.5\n\n[lighting]",
        1,
    )
}

#[test]
fn every_number_of_the_default_scene_is_refused_cleanly_or_runs() {
    let base = tiny_scene_with_every_key();
    let d0 = tempfile::tempdir().unwrap();
    if let Err(e) = Scene::parse(&base, d0.path().to_path_buf()).and_then(|s| make_plan(&s)) {
        panic!("the base scene is refused: {e:#}");
    }
    let cases = variants(&base);
    // The default scene's numbers: lattice, simulation, atmosphere, sources,
    // lighting, sun, sky, ground, camera, render (about 60 of them).
    assert!(cases.len() > 300, "only {} variants: is the default scene still parsed?", cases.len());
    let dir = tempfile::tempdir().unwrap();
    let mut bad = Vec::new();
    let mut refused = 0;
    for (n, (what, text)) in cases.iter().enumerate() {
        let d = dir.path().join(n.to_string());
        std::fs::create_dir(&d).unwrap();
        let parsed = Scene::parse(text, d.clone());
        let planned = parsed
            .as_ref()
            .map_err(|e| format!("{e:#}"))
            .and_then(|s| make_plan(s).map_err(|e| format!("{e:#}")));
        match planned {
            Err(e) => {
                refused += 1;
                // A refusal names the key it is about (toml's own errors name
                // the key's line and column instead).
                let key = what.split(['[', ' ']).next().unwrap();
                let leaf = key.rsplit('.').next().unwrap();
                if !(e.contains(leaf) || e.contains("line")) {
                    bad.push(format!("{what}: refused without naming the key: {e}"));
                }
            }
            // The plan is the gate: what it accepts must run.
            Ok(_) => {
                if let Err(e) = plan_and_run(text, &d) {
                    bad.push(format!("{what}: the plan accepted it, the run failed: {e}"));
                }
            }
        }
        std::fs::remove_dir_all(&d).unwrap();
    }
    assert!(bad.is_empty(), "{} of {} variants misbehave:\n{}", bad.len(), cases.len(), bad.join("\n"));
    assert!(refused > 0 && refused < cases.len(), "{refused} of {} refused", cases.len());
}

fn plan_file(dir: &Path, text: &str) -> std::process::Output {
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    cumulus(&["plan", path.to_str().unwrap()])
}

#[test]
fn sizes_counts_and_tiny_voxels_are_refused_by_the_plan_with_key_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let base = tiny_scene();
    for (from, to, key) in [
        ("voxel_size = 50.0", "voxel_size = 1e-300", "line 7, key lattice.voxel_size"),
        ("bubbles = 14", "bubbles = 1000000000", "key sources.bubbles"),
        ("steps = 2", "steps = 100000000", "key simulation.steps"),
        ("path = \"cumulus_default.png\"", "path = \"cumulus_default.png\"\nframes = 100000", "frames"),
        ("size = [8, 8, 8]", "size = [8, 8, 10000000]", "key lattice.size"),
        ("origin = [-3175.0, -3175.0, 25.0]", "origin = [1e300, 0.0, 0.0]", "key lattice.origin"),
        ("direction = [0.4, -0.3, 0.87]", "direction = [1e300, 0.0, 1.0]", "key sun.direction"),
        ("intensity = 8.0", "intensity = 1e300", "key sun.intensity"),
        ("[lighting]", "[detail]\ngain = 2.0\n\n[lighting]", "key detail.gain"),
        ("[lighting]", "[detail]\noctaves = 100\n\n[lighting]", "key detail.octaves"),
        ("[lighting]", "[detail]\nlacunarity = 0.0\n\n[lighting]", "key detail.lacunarity"),
        ("[lighting]", "[detail]\nsharpen = 5.0\n\n[lighting]", "key detail.sharpen"),
    ] {
        assert!(base.contains(from), "{from}");
        let o = plan_file(dir.path(), &base.replacen(from, to, 1));
        assert_clean_failure(&o, &[key]);
    }
    // A lapse rate in range that still freezes the lattice's top past the
    // saturation curve's pole (99 K/km over 3.5 km, below the inversion).
    let text = base
        .replace("lapse_rate = 6.5", "lapse_rate = 99.0")
        .replace("voxel_size = 50.0", "voxel_size = 500.0")
        .replace("inversion_height = 1600.0", "inversion_height = 5000.0");
    assert_clean_failure(&plan_file(dir.path(), &text), &["key atmosphere.lapse_rate", "ambient air"]);
}

#[test]
fn outputs_that_cannot_be_written_are_refused_before_any_work() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::create_dir(dir.path().join("folder")).unwrap();
    let report = "path = \"cumulus_default.json\"";
    let base = tiny_scene();
    assert!(base.contains(report));
    for (path, expect) in [
        ("", "the path is empty"),
        ("folder", "is a folder"),
        ("missing/r.json", "does not exist"),
        ("/proc/r.json", "not writable"),
        ("cumulus_default.vdb", "also the path of output.vdb.0.path"),
    ] {
        let text = base.replace(report, &format!("path = {path:?}"));
        let o = plan_file(dir.path(), &text);
        assert_clean_failure(&o, &["output.report.path", expect]);
        // And `run` stops there too: nothing is written.
        let before = files_in(dir.path());
        let o = cumulus(&["run", dir.path().join("scene.toml").to_str().unwrap()]);
        assert_clean_failure(&o, &["output.report.path"]);
        assert_eq!(files_in(dir.path()), before, "{path:?}: a refused run wrote files");
    }
    // Two previews of one path.
    let text = base.replace(
        "[[output.preview]]\npath = \"cumulus_default.png\"",
        "[[output.preview]]\npath = \"p.png\"\n[[output.preview]]\npath = \"./p.png\"",
    );
    assert_clean_failure(
        &plan_file(dir.path(), &text),
        &["output.preview.1.path", "p.png", "output.preview.0.path"],
    );
}

#[test]
fn a_scene_without_steps_is_refused_by_the_plan() {
    let dir = tempfile::tempdir().unwrap();
    let o = plan_file(dir.path(), &tiny_scene().replace("steps = 2", "steps = 0"));
    assert_clean_failure(&o, &["simulation.steps is 0"]);
    let o = plan_file(dir.path(), &tiny_scene());
    assert!(o.status.success(), "{}", stderr(&o));
}
