//! `cumulus accuracy --quick`: the real sweep (simulation, lighting, both
//! renderers, a Mantaflow bake and Cycles through Blender) at a small size.
//! Its figures are not fixed here; what is asserted is the table's shape and
//! that errors shrink as the accurate knobs grow.

use std::process::Command;

use serde_json::Value;

fn rows(cloud: &Value) -> Vec<&Value> {
    cloud["rows"].as_array().expect("rows").iter().collect()
}

fn row<'a>(cloud: &'a Value, setting: &str) -> &'a Value {
    rows(cloud)
        .into_iter()
        .find(|r| r["setting"] == setting)
        .unwrap_or_else(|| panic!("cloud {}: no row '{setting}'", cloud["name"]))
}

fn error(cloud: &Value, setting: &str) -> f64 {
    row(cloud, setting)["vs_reference"]["relative_rmse"].as_f64().expect("a number")
}

#[test]
fn the_quick_sweep_writes_its_page_and_its_errors_shrink_as_the_accurate_knobs_grow() {
    let dir = tempfile::tempdir().unwrap();
    let page = dir.path().join("accuracy.md");
    let out = Command::new(env!("CARGO_BIN_EXE_cumulus"))
        .args(["accuracy", "--quick", "--samples", "4", "--bounces", "16", "--json", "--page"])
        .arg(&page)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "cumulus accuracy failed: {stderr}");
    let report: Value = serde_json::from_slice(&out.stdout).expect("--json prints the report");
    let written: Value =
        serde_json::from_str(&std::fs::read_to_string(page.with_extension("json")).unwrap()).unwrap();
    assert_eq!(report, written, "the report beside the page is the one printed");

    let clouds = report["clouds"].as_array().unwrap();
    let names: Vec<&str> = clouds.iter().map(|c| c["name"].as_str().unwrap()).collect();
    assert_eq!(names, ["default", "thin", "thick", "mantaflow"]);
    let expected = [
        "baseline",
        "converged",
        "1 band",
        "2 bands",
        "4 bands",
        "5 bands",
        "δ-M off",
        "16 directions",
        "lattice ½",
        "nearest",
        "trilinear",
        "padding 1",
        "full precision",
        "depth none",
        "depth linear",
        "one volume",
        "ray-marched",
        "converged, ray-marched",
        "path-traced 4%, ray-marched",
        "reference",
    ];
    for c in clouds {
        let settings: Vec<&str> = rows(c).iter().map(|r| r["setting"].as_str().unwrap()).collect();
        let ours: Vec<&str> = settings.iter().copied().filter(|s| !s.starts_with("Cycles")).collect();
        assert_eq!(ours, expected, "cloud {}", c["name"]);
        for r in rows(c) {
            let t = &r["seconds"];
            let e = r["vs_reference"]["relative_rmse"].as_f64().unwrap();
            assert!(e.is_finite() && e >= 0.0, "cloud {}, {}: error {e}", c["name"], r["setting"]);
            assert!(t["total"].as_f64().unwrap() > 0.0 && t["frame"].as_f64().unwrap() > 0.0);
            if r["external"] == false {
                let sum =
                    ["lighting", "spectra", "frame"].iter().map(|k| t[k].as_f64().unwrap()).sum::<f64>();
                assert!((sum - t["total"].as_f64().unwrap()).abs() < 1e-9, "total is the stages' sum");
            }
        }
        // The reference is exact against itself and nothing cheaper reaches it.
        assert_eq!(error(c, "reference"), 0.0);
        assert_eq!(row(c, "reference")["front"], true);
        // Converged light is closer than the fast mode's once both are ray-marched.
        assert!(
            error(c, "converged, ray-marched") < error(c, "ray-marched"),
            "cloud {}: converged {} vs fast {}",
            c["name"],
            error(c, "converged, ray-marched"),
            error(c, "ray-marched")
        );
        // The depth term is what keeps the Fourier preview near the truth
        // where the cloud is thick; through the thin one the eye sees
        // almost everything (measured: none 0.018, ψ 0.023), and both are close.
        let (none, psi) = (error(c, "depth none"), error(c, "baseline"));
        if c["name"] == "thin" {
            assert!(none < 0.05 && psi < 0.05, "thin cloud: depth none {none}, ψ {psi}");
        } else {
            assert!(none > psi, "cloud {}: depth none {none}, ψ {psi}", c["name"]);
        }
        // Slabs per cloud composited in depth (the baseline) draw the same
        // light nearer to how the ray march draws it than the paper's one
        // volume does, where clouds are thick: their means on the cloud lie
        // closer to the "ray-marched" row's. (Against the reference, whose
        // light is the converged mode's, the one volume's overbright sum
        // can cancel the fast light's darkness instead: on the quick page's
        // default, 0.38 against 0.53.)
        if c["name"] != "thin" {
            let mean = |s: &str| row(c, s)["vs_reference"]["mean_on_cloud"].as_f64().unwrap();
            let marched = mean("ray-marched");
            let (one, slabs) = ((mean("one volume") - marched).abs(), (mean("baseline") - marched).abs());
            assert!(
                slabs < one,
                "cloud {}: off the ray march by {one} (one volume), {slabs} (slabs)",
                c["name"]
            );
        }
        // The fastest of our settings is on the front, whatever its error.
        let fastest = rows(c)
            .into_iter()
            .filter(|r| r["external"] == false)
            .min_by(|a, b| {
                a["seconds"]["total"].as_f64().unwrap().total_cmp(&b["seconds"]["total"].as_f64().unwrap())
            })
            .unwrap();
        assert_eq!(fastest["front"], true, "cloud {}: {}", c["name"], fastest["setting"]);
        assert_eq!(c["uses"].as_array().unwrap().len(), 3);
    }

    // Cycles ran on the default cloud: two seeds, and the preview it saw
    // is the sweep's baseline.
    let d = &clouds[0];
    let cycles = &d["cycles"];
    assert!(cycles["preview_check"].as_f64().unwrap() < 1e-3);
    assert!(cycles["noise"]["relative_rmse"].as_f64().unwrap() > 0.0, "two seeds differ");
    let traced = rows(d)
        .into_iter()
        .find(|r| r["setting"].as_str().unwrap().starts_with("Cycles path-traced"))
        .unwrap();
    assert!(traced["vs_cycles"]["relative_rmse"].as_f64().unwrap() > 0.0);
    // Cycles sees the reference's image rather than X-ray emission. (The
    // quick page's Cycles runs few samples on a small cloud: finer claims,
    // such as the reference beating the baseline, are the full page's.)
    let vs_cycles = |s: &str| row(d, s)["vs_cycles"]["relative_rmse"].as_f64().unwrap();
    assert!(
        vs_cycles("reference") < vs_cycles("depth none"),
        "{} vs {}",
        vs_cycles("reference"),
        vs_cycles("depth none")
    );

    // The page: a table per cloud, the three uses, the plot and the images.
    let text = std::fs::read_to_string(&page).unwrap();
    for c in names {
        assert!(text.contains(&format!("### {c}\n")), "the page has a table for {c}");
    }
    for u in ["interactive orbit", "look-development", "final export"] {
        assert!(text.contains(&format!("| {u} |")), "the page says what {u} should pick");
    }
    let folder = dir.path().join("accuracy");
    for f in ["front.png", "default_0.png", "default_1.png"] {
        let png = image::open(folder.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(png.width() > 0);
        assert!(text.contains(&format!("accuracy/{f}")), "the page shows {f}");
    }
}

#[test]
fn bad_options_are_refused_before_any_work() {
    for (args, says) in [
        (vec!["--page", "x.txt"], "--page must be a .md file"),
        (vec!["--repeats", "0"], "--repeats"),
        (vec!["--previous", "/nonexistent/old.json"], "/nonexistent/old.json"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_cumulus")).arg("accuracy").args(&args).output().unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{args:?}: {stderr}");
        assert!(stderr.contains(says) && !stderr.contains("panicked"), "{args:?}: {stderr}");
    }
}
