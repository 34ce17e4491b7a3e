//! `cumulus compare` end to end: the pipeline, Blender headless twice, the
//! side-by-side picture and its metrics.

use crate::common;

use common::{assert_clean_failure, cumulus, stderr, stdout};

/// `cumulus compare` of a small scene into `DIR/cmp`, with `extra` options.
fn compare(dir: &std::path::Path, extra: &[&str]) -> (std::process::Output, std::path::PathBuf) {
    let text = common::small_default_scene([24, 24, 12], 250.0, 40, 2, [32, 16]);
    let (scene, out) = (dir.join("scene.toml"), dir.join("cmp"));
    std::fs::write(&scene, text).unwrap();
    let args = [&["compare", scene.to_str().unwrap(), "-o", out.to_str().unwrap()], extra].concat();
    (cumulus(&args), out)
}

#[test]
fn compare_writes_the_side_by_side_picture_and_its_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = compare(dir.path(), &["--samples", "8", "--json"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    println!("{}", serde_json::to_string_pretty(&r).unwrap());
    let png = image::open(out.join("compare.png")).unwrap().to_rgb8();
    // Four panels of 32x16, the heat map's scale bar below.
    assert_eq!(png.width(), 4 * 32);
    assert!(png.height() > 16);
    assert!(r["cloud_pixels"].as_u64().unwrap() > 0, "the cloud is in view");
    for key in [
        "preview_vs_path_traced",
        "preview_vs_baked",
        "baked_vs_path_traced",
        "ray_marched_vs_path_traced",
        "path_traced_noise",
    ] {
        let m = &r[key];
        for k in ["rmse", "relative_rmse", "mean_relative_error_on_cloud"] {
            let v = m[k].as_f64().unwrap();
            assert!(v.is_finite() && v >= 0.0, "{key}.{k} = {v}");
        }
        let ssim = m["ssim"].as_f64().unwrap();
        assert!(ssim > -1.0 && ssim < 1.0, "{key}.ssim = {ssim}: different renders, not identical ones");
    }
    // The renders differ from each other but see the same cloud in the same
    // place: the baked Cycles render (cumulus's own light) is nearer to the
    // preview than to a blank sky.
    assert!(r["preview_vs_baked"]["relative_rmse"].as_f64().unwrap() < 0.5);
    assert!(r["seconds"]["cycles_baked"].as_f64().unwrap() > 0.0);
    // Two seeds: two different path-traced renders of the same cloud.
    let m = &r["mean_on_cloud"];
    let (a, b) = (m["path_traced"].as_f64().unwrap(), m["path_traced_second"].as_f64().unwrap());
    assert!(a > 0.0 && b > 0.0 && a != b, "path-traced means {a} and {b}");
    assert!((a / b - 1.0).abs() < 0.3, "path-traced means {a} and {b} differ by more than noise");
    assert!(r["path_traced_noise"]["relative_rmse"].as_f64().unwrap() > 0.0);
    assert!(out.join("compare.json").exists());
}

#[test]
fn compare_without_blender_says_so() {
    let dir = tempfile::tempdir().unwrap();
    let (o, out) = compare(dir.path(), &["--blender", "/nonexistent/blender"]);
    assert_clean_failure(&o, &["/nonexistent/blender", "--blender"]);
    assert!(!out.join("compare.png").exists());
}

#[test]
fn a_failing_blender_script_brings_its_log_into_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let script = dir.path().join("broken.py");
    std::fs::write(&script, "import sys\nprint('the script reached line 2', file=sys.stderr)\nsys.exit(3)\n")
        .unwrap();
    let (o, out) = compare(dir.path(), &["--script", script.to_str().unwrap()]);
    assert_clean_failure(&o, &["Blender failed", "the script reached line 2", "Cycles render (baked)"]);
    assert!(!out.join("compare.png").exists());
}
