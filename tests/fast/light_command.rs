//! `cumulus light` and the light stage of `cumulus run`, end to end through
//! real `.vdb` files read back by python3-openvdb and `vdb_print`.

use crate::common;

use common::{assert_clean_failure, cumulus, files_in, python, run_tool, stderr, stdout};
use cumulus::grid::{self, GridData, Metadata, NamedGrid, ScalarGrid};
use cumulus::light::{self, accuracy};
use cumulus::scene::Scene;
use cumulus::vdb::{self, WriteOptions};

fn write_density(path: &std::path::Path, grid: ScalarGrid, name: &str) {
    vdb::write(path, &[NamedGrid::fog(name, grid)], &Metadata::new(), &WriteOptions::default()).unwrap();
}

#[test]
fn light_writes_sh_grids_that_independent_readers_see() {
    let dir = tempfile::tempdir().unwrap();
    let (input, output) = (dir.path().join("cloud.vdb"), dir.path().join("lit.vdb"));
    let density = accuracy::sphere(12, 6.0);
    write_density(&input, density.clone(), "density");
    let o = cumulus(&["light", input.to_str().unwrap(), output.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let active = density.data().iter().filter(|v| **v > 1e-4).count();
    assert_eq!(report["active_voxels"], active);

    // The same lighting through the library, with the default scene's
    // settings, of the grid as the command reads it (its active box).
    let settings = light::Settings::from_scene(&Scene::default_scene());
    let density = vdb::read_scalar(&input, "density", vdb::Region::Active).unwrap();
    let lit = light::light(&density, &settings).unwrap();
    let grids = lit.grids(&density).unwrap();
    let names: Vec<String> = grids.iter().map(|g| g.name.clone()).collect();
    assert_eq!(
        names.len(),
        3 * 9 + 1,
        "sun, sky zenith and sky horizon, 9 coefficients each, and the sun's transmittance"
    );
    assert!(names.contains(&"sun_transmittance".to_string()));
    for k in 0..9 {
        assert!(names.contains(&format!("sh_{k}")) && names.contains(&format!("sky_zenith_sh_{k}")));
    }

    // python3-openvdb: grid names, metadata, active voxels and values.
    let script = r#"
import sys, json, numpy as np, pyopenvdb as vdb
grids, meta = vdb.readAll(sys.argv[1])
out = {"meta": {k: (list(v) if isinstance(v, tuple) else v) for k, v in meta.items()}, "grids": {}}
for g in grids:
    lo, hi = g.evalActiveVoxelBoundingBox()
    a = np.zeros(tuple(h - l + 1 for l, h in zip(lo, hi)), np.float32)
    g.copyToArray(a, ijk=lo)
    out["grids"][g.name] = {"active": g.activeVoxelCount(), "lo": list(lo), "sum": float(a.sum(dtype=np.float64))}
print(json.dumps(out))
"#;
    let py: serde_json::Value = serde_json::from_str(&python(script, &[output.to_str().unwrap()])).unwrap();
    assert_eq!(py["meta"]["sh_bands"], 3);
    assert!(py["meta"]["sh_basis"].as_str().unwrap().contains("no Condon-Shortley phase"));
    assert_eq!(py["meta"]["light_mode"], "fast");
    assert_eq!(py["meta"]["sh_components"], "sun sky_zenith sky_horizon");
    let sun = py["meta"]["sun_direction"].as_array().unwrap();
    assert!((sun[2].as_f64().unwrap() - settings.sun.z as f64).abs() < 1e-6);
    assert_eq!(py["grids"]["density"]["active"], density.data().iter().filter(|v| **v > 0.0).count());
    // The light is active in the cloud and, for renderers that interpolate,
    // one voxel into the air around it (26-neighbours).
    let d = density.dims().map(|n| n as i64);
    let cloud = |c: [i64; 3]| {
        (0..3).all(|a| c[a] >= 0 && c[a] < d[a])
            && density.get(c[0] as usize, c[1] as usize, c[2] as usize) > 1e-4
    };
    let around = |c: [i64; 3]| {
        (0..27)
            .map(move |m| [c[0] + m % 3 - 1, c[1] + (m / 3) % 3 - 1, c[2] + m / 9 - 1])
            .filter(move |q| *q != c)
    };
    let all = (0..d[0] * d[1] * d[2]).map(|n| [n % d[0], (n / d[0]) % d[1], n / (d[0] * d[1])]);
    let shell: Vec<[i64; 3]> = all.filter(|&c| !cloud(c) && around(c).any(cloud)).collect();
    assert!(!shell.is_empty());
    for g in &grids {
        let p = &py["grids"][&g.name];
        assert_eq!(
            p["active"],
            active + shell.len(),
            "{}: the cloud's voxels and the shell are active",
            g.name
        );
        let GridData::Scalar(data) = &g.data else { panic!("{} is a float grid", g.name) };
        let want: f64 = data.data().iter().map(|v| *v as f64).sum();
        let got = p["sum"].as_f64().unwrap();
        assert!((got - want).abs() <= 1e-5 * want.abs().max(1.0), "{}: {got} vs {want}", g.name);
    }
    // sh_0 is the mean incident light: non-negative everywhere it is active;
    // a shell voxel holds the mean of the cloud voxels it touches.
    let GridData::Scalar(sh0) = &grids.iter().find(|g| g.name == "sh_0").unwrap().data else { panic!() };
    assert!(sh0.data().iter().all(|v| *v >= 0.0));
    let at = |c: [i64; 3]| sh0.get(c[0] as usize, c[1] as usize, c[2] as usize);
    for &c in shell.iter().step_by(7) {
        let touched: Vec<f32> = around(c).filter(|q| cloud(*q)).map(at).collect();
        let mean = touched.iter().sum::<f32>() / touched.len() as f32;
        assert!(
            (at(c) - mean).abs() <= 1e-6 * mean.abs().max(1e-3),
            "shell voxel {c:?}: {} vs {mean}",
            at(c)
        );
    }
    let GridData::Scalar(t) = &grids.iter().find(|g| g.name == "sun_transmittance").unwrap().data else {
        panic!()
    };
    assert!(t.data().iter().all(|v| (0.0..=1.0).contains(v)) && t.data().iter().any(|v| *v > 0.5));
    let listing = run_tool("vdb_print", &["-l", output.to_str().unwrap()]);
    for name in ["density", "sh_0", "sh_8", "sky_horizon_sh_4"] {
        assert!(listing.contains(name), "vdb_print lacks {name}:\n{listing}");
    }
}

#[test]
fn run_lights_a_simulated_cloud_and_writes_its_sh_grids() {
    let dir = tempfile::tempdir().unwrap();
    let text = common::small_default_scene([32, 32, 16], 200.0, 60, 2, [512, 256]);
    let path = dir.path().join("scene.toml");
    std::fs::write(&path, text).unwrap();
    let o = cumulus(&["run", path.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(report["lighting"][0]["bands"], 2);
    let info = vdb::inspect(&dir.path().join("cumulus_default.vdb"), false).unwrap();
    let names: Vec<&str> = info.grids.iter().map(|g| g.name.as_str()).collect();
    assert!(names.contains(&"density") && names.contains(&"sh_3") && !names.contains(&"sh_4"), "{names:?}");
    for key in ["sh_bands", "sh_basis", "step", "cml_viscosity", "sun_color"] {
        assert!(info.metadata.contains_key(key), "metadata lacks {key}");
    }
}

#[test]
fn bad_inputs_get_clear_errors_and_no_output() {
    let dir = tempfile::tempdir().unwrap();
    let p = |n: &str| dir.path().join(n).to_str().unwrap().to_string();
    let out = p("out.vdb");
    // A missing file.
    assert_clean_failure(&cumulus(&["light", &p("missing.vdb"), &out]), &["missing.vdb"]);
    // An output that is not a .vdb.
    assert_clean_failure(&cumulus(&["light", &p("missing.vdb"), &p("out.npy")]), &["out.npy", ".vdb"]);
    // No density grid.
    write_density(&dir.path().join("temp.vdb"), accuracy::sphere(4, 1.0), "temperature");
    assert_clean_failure(
        &cumulus(&["light", &p("temp.vdb"), &out]),
        &["no grid named 'density'", "temperature"],
    );
    // A vec3 grid called density.
    let v = cumulus::grid::VectorGrid::from_vec([2, 2, 2], 1.0, [0.0; 3], vec![[1.0, 0.0, 0.0]; 8]).unwrap();
    vdb::write(
        &dir.path().join("vec.vdb"),
        &[NamedGrid::vector("density", v)],
        &Metadata::new(),
        &WriteOptions::default(),
    )
    .unwrap();
    assert_clean_failure(&cumulus(&["light", &p("vec.vdb"), &out]), &["vec3s", "scalar"]);
    // NaN and negative density, with the voxel named.
    let mut nan = accuracy::sphere(6, 1.0);
    nan.data_mut()[1 + 6 * (2 + 6 * 3)] = f32::NAN;
    vdb::write(
        &dir.path().join("nan.vdb"),
        &[NamedGrid::fog("density", nan)],
        &Metadata::new(),
        &WriteOptions { allow_nonfinite: true, ..Default::default() },
    )
    .unwrap();
    assert_clean_failure(&cumulus(&["light", &p("nan.vdb"), &out]), &["nan.vdb", "not finite"]);
    // Out-of-range options name the setting.
    write_density(&dir.path().join("ok.vdb"), accuracy::sphere(4, 1.0), "density");
    assert_clean_failure(&cumulus(&["light", &p("ok.vdb"), &out, "--bands", "9"]), &["lighting.bands"]);
    assert_clean_failure(&cumulus(&["light", &p("ok.vdb"), &out, "--g", "1"]), &["lighting.phase_g"]);
    assert_clean_failure(
        &cumulus(&["light", &p("ok.vdb"), &out, "--sun", "1,2"]),
        &["--sun", "three numbers"],
    );
    // A sun given on the command line, below the cloud, normalised.
    let o = cumulus(&["light", &p("ok.vdb"), &p("sun.vdb"), "--sun", "0,0,-2"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let meta = vdb::inspect(&dir.path().join("sun.vdb"), false).unwrap().metadata;
    assert_eq!(meta.get("sun_direction"), Some(&grid::Meta::Vec3([0.0, 0.0, -1.0])));
    // The output may not replace the input.
    assert_clean_failure(&cumulus(&["light", &p("ok.vdb"), &p("ok.vdb")]), &["replace the input"]);
    assert!(
        !files_in(dir.path()).iter().any(|f| f.starts_with("out") || f.contains(".tmp")),
        "{:?}",
        files_in(dir.path())
    );
}

/// `cumulus light` keeps the input's other grids (a simulation's velocity
/// for motion blur, its temperature): pyopenvdb reads them back from the lit
/// file with the same values; `--drop` leaves one out; a stale light of the
/// input is replaced, not kept.
#[test]
fn light_keeps_the_inputs_other_grids_unless_dropped() {
    let dir = tempfile::tempdir().unwrap();
    let (input, lit, lean) =
        (dir.path().join("sim.vdb"), dir.path().join("lit.vdb"), dir.path().join("lean.vdb"));
    let density = accuracy::sphere(10, 4.0);
    let mut temperature = density.clone();
    temperature.data_mut().iter_mut().enumerate().for_each(|(n, v)| *v = 280.0 + (n % 7) as f32);
    let mut velocity = grid::VectorGrid::new(density.dims(), 1.0, [0.0; 3]).unwrap();
    velocity.data_mut().iter_mut().enumerate().for_each(|(n, v)| *v = [n as f32 * 0.01, -1.0, 2.5]);
    let grids = [
        NamedGrid::fog("density", density),
        NamedGrid::fog("temperature", temperature.clone()),
        NamedGrid::vector("velocity", velocity.clone()),
        NamedGrid::fog("sh_0", ScalarGrid::new([2, 2, 2], 1.0, [0.0; 3]).unwrap()),
    ];
    vdb::write(&input, &grids, &Metadata::new(), &WriteOptions::default()).unwrap();
    let o = cumulus(&["light", input.to_str().unwrap(), lit.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stdout(&o).contains("kept from the input: temperature, velocity"), "{}", stdout(&o));
    let script = r#"
import sys, json, numpy as np, pyopenvdb as vdb
grids, meta = vdb.readAll(sys.argv[1])
out = {"names": sorted(g.name for g in grids)}
for g in grids:
    if g.name in ("temperature", "velocity"):
        lo, hi = g.evalActiveVoxelBoundingBox()
        shape = (3,) if g.name == "velocity" else ()
        a = np.zeros(tuple(h - l + 1 for l, h in zip(lo, hi)) + shape, np.float32)
        g.copyToArray(a, ijk=lo)
        out[g.name] = {"lo": list(lo), "sum": float(a.astype(np.float64).sum())}
print(json.dumps(out))
"#;
    let py: serde_json::Value = serde_json::from_str(&python(script, &[lit.to_str().unwrap()])).unwrap();
    let names: Vec<&str> = py["names"].as_array().unwrap().iter().map(|n| n.as_str().unwrap()).collect();
    assert!(names.contains(&"temperature") && names.contains(&"velocity"), "{names:?}");
    assert_eq!(names.iter().filter(|n| n.contains("sh_")).count(), 27, "the new light only: {names:?}");
    let sum = |v: &[f32]| v.iter().map(|&x| x as f64).sum::<f64>();
    let t_sum = py["temperature"]["sum"].as_f64().unwrap();
    assert!((t_sum - sum(temperature.data())).abs() < 1e-6 * t_sum, "temperature {t_sum}");
    let v_sum = py["velocity"]["sum"].as_f64().unwrap();
    let want = sum(velocity.data().as_flattened());
    assert!((v_sum - want).abs() < 1e-5 * want.abs(), "velocity {v_sum} against {want}");
    let o = cumulus(&["light", input.to_str().unwrap(), lean.to_str().unwrap(), "--drop", "velocity"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let names: Vec<String> = vdb::inspect(&lean, false).unwrap().grids.into_iter().map(|g| g.name).collect();
    assert!(
        names.contains(&"temperature".to_string()) && !names.contains(&"velocity".to_string()),
        "{names:?}"
    );
    let o = cumulus(&["light", input.to_str().unwrap(), lean.to_str().unwrap(), "--drop", "nope"]);
    assert!(!o.status.success() && stderr(&o).contains("--drop nope"), "{}", stderr(&o));
}

/// `cumulus pack` puts a lit cloud's light into 8 channels whose J(d),
/// evaluated here from the packed file by docs/engines.md's formula,
/// reproduces the renderers' J(d) of the SH grids (every band, the beam
/// with the exact lobe) within the page's 2% RMS; it agrees with the figure
/// the command reports, and the direction term earns its channels (without
/// it the error is larger).
#[test]
fn packed_light_reproduces_the_sh_light_within_the_stated_error() {
    use cumulus::light::lit_grid::{LitGrids, ViewWeights};
    let dir = tempfile::tempdir().unwrap();
    let (bare, lit, packed) =
        (dir.path().join("bare.vdb"), dir.path().join("lit.vdb"), dir.path().join("p.vdb"));
    write_density(&bare, accuracy::sphere(20, 8.0), "density");
    let o = cumulus(&["light", bare.to_str().unwrap(), lit.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cumulus(&["pack", lit.to_str().unwrap(), packed.to_str().unwrap(), "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(report["channels"], 8);

    // The SH light as the renderers read it.
    let info = vdb::inspect(&lit, false).unwrap();
    let names: Vec<&str> = info.grids.iter().map(|g| g.name.as_str()).collect();
    let mut grids = vdb::read_grids(&lit, &names, vdb::Region::Active).unwrap();
    let at = grids.iter().position(|g| g.name == "density").unwrap();
    let GridData::Scalar(sigma_t) = grids.remove(at).data else { panic!() };
    let mut meta = info.grids[at].metadata.clone();
    meta.extend(info.metadata.clone());
    let light = LitGrids::read(&sigma_t, grids, &meta, "lit").unwrap();
    let (bands, truncation) = (light.bands, light.truncation);
    let scattered = light.scattered();
    let sun = scattered.sun.as_ref().unwrap();

    // The packed channels, and the formula's constants from the packed file's metadata.
    let p = vdb::inspect(&packed, false).unwrap();
    let float = |k: &str| match p.metadata.get(k) {
        Some(grid::Meta::Float(v)) => *v as f32,
        other => panic!("{k}: {other:?}"),
    };
    let vec3 = |k: &str| match p.metadata.get(k) {
        Some(grid::Meta::Vec3(v)) => v.map(|c| c as f32),
        other => panic!("{k}: {other:?}"),
    };
    let (g, f, sun_dir, sun_color) =
        (float("phase_g"), float("delta_m_fraction"), vec3("sun_direction"), vec3("sun_color"));
    // The packed grids start at the lit density's first voxel, index 0.
    let last = sigma_t.dims().map(|n| n as i32 - 1);
    let read = |name: &str| vdb::read_grid(&packed, name, vdb::Region::Bounds([0; 3], last)).unwrap().data;
    let (GridData::Vector(color), GridData::Vector(direction), GridData::Scalar(t)) =
        (read("scatter_color"), read("scatter_direction"), read("sun_transmittance"))
    else {
        panic!("packed grid types")
    };
    assert_eq!(color.dims(), sigma_t.dims());
    let hg =
        |cos: f32| (1.0 - g * g) / (4.0 * std::f32::consts::PI * (1.0 + g * g - 2.0 * g * cos).powf(1.5));

    let error = |with_direction: bool| {
        let (mut diff, mut total) = (0.0f64, 0.0f64);
        for d in cumulus::export::engine::fibonacci_sphere(64) {
            let weights = ViewWeights::new(bands, &truncation, Some(sun.direction), d);
            let cos = sun_dir[0] * d.x + sun_dir[1] * d.y + sun_dir[2] * d.z;
            for n in 0..sigma_t.len() {
                let s = color.data()[n];
                if s == [0.0; 3] {
                    continue;
                }
                let w = if with_direction { direction.data()[n] } else { [0.0; 3] };
                let beam = t.data()[n] * hg(cos) / (1.0 - f);
                for ch in 0..3 {
                    let exact: f32 = scattered
                        .lights
                        .iter()
                        .map(|l| {
                            let c: Vec<f32> = l.coefficients.iter().map(|g| g.data()[n]).collect();
                            l.color[ch] * weights.radiance(&c, 0.0)
                        })
                        .sum::<f32>()
                        + sun.color[ch] * sun.transmittance.data()[n] * weights.beam.unwrap();
                    let packed = s[ch] * (1.0 + w[0] * d.x + w[1] * d.y + w[2] * d.z) + sun_color[ch] * beam;
                    diff += ((packed - exact) as f64).powi(2);
                    total += (exact as f64).powi(2);
                }
            }
        }
        (diff / total).sqrt()
    };
    let (with, without) = (error(true), error(false));
    eprintln!("packed J(d): {:.2}% RMS, {:.2}% without the direction term", 100.0 * with, 100.0 * without);
    assert!(with <= 0.02, "packed J(d) is {:.2}% RMS off the SH light", 100.0 * with);
    assert!(without > 1.5 * with, "the direction term helps: {with} with, {without} without");
    let reported = report["packing_error"].as_f64().unwrap();
    assert!((reported - with).abs() < 1e-3, "reported {reported}, measured {with}");
}
