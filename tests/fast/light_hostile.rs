//! Lighting that does not converge, extreme and non-finite densities, and
//! the preview of an extreme density.

use crate::common;

use common::{assert_clean_failure, cumulus, stderr, stdout};
use cumulus::grid::{self, Meta, Metadata, NamedGrid, ScalarGrid};
use cumulus::light;
use cumulus::scene::{LightMode, Scene};
use cumulus::vdb::{self, WriteOptions};

/// A 3³ fog of σt 0.5 with a centre voxel of σt `centre`.
fn fog(centre: f32) -> ScalarGrid {
    let mut g = ScalarGrid::from_vec([3, 3, 3], 1.0, [0.0; 3], vec![0.5; 27]).unwrap();
    g.set(1, 1, 1, centre);
    g
}

fn write(path: &std::path::Path, grid: ScalarGrid) {
    vdb::write(path, &[NamedGrid::fog("density", grid)], &Metadata::new(), &WriteOptions::default()).unwrap();
}

#[test]
fn albedo_one_and_g_minus_0_99_converge_to_a_finite_non_negative_light() {
    // Albedo 1 and g = −0.99 on three bands: the clamped, ringing lobe. Plain
    // iteration with Aitken jumps once grew sh_0 to 2e36 here; the
    // accelerated solve reaches its fixed point.
    let dir = tempfile::tempdir().unwrap();
    let (input, output) = (dir.path().join("fog.vdb"), dir.path().join("lit.vdb"));
    write(&input, fog(5.0));
    // `--g -0.99`: a negative number after a space is a value, not an option.
    let mut args = vec!["light", input.to_str().unwrap(), output.to_str().unwrap()];
    args.extend(["--mode", "converged", "--albedo", "1.0", "--g", "-0.99", "--json"]);
    let o = cumulus(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(r["light_converged"], true, "{r}");
    let sh0 = vdb::read_scalar(&output, "sh_0", vdb::Region::Active).unwrap();
    assert!(sh0.data().iter().all(|v| v.is_finite() && *v >= 0.0), "sh_0 finite and non-negative");
    assert!(sh0.data().iter().any(|v| *v > 0.0));
}

#[test]
fn a_diverging_converged_solve_is_refused() {
    // No scene reaches it (albedo ≤ 1 and the accelerated solve converge);
    // the guard is for the solver itself: a medium that gains energy at
    // every scattering (albedo 1.2) must be stopped and marked unusable,
    // by either method.
    use cumulus::light::converged::{self, Method};
    use cumulus::light::model::{Component, Environment, Medium};
    use cumulus::light::{fast, sh, Effects};
    let grid = light::accuracy::sphere(8, 20.0);
    let medium = Medium { sigma_t: grid.data(), dims: grid.dims(), voxel_size: 1.0, albedo: 1.2, g: 0.3 };
    let env = Environment { sun: glam::Vec3::Z, ground_albedo: None };
    let dirs = sh::Quadrature::fibonacci(32);
    for method in [Method::Plain, Method::Accelerated] {
        let start = fast::light(
            fast::Kernel::Sparse,
            fast::Backward::Background,
            &medium,
            &env,
            &[Component::Sun],
            &Effects::all(),
            2,
            &dirs,
        )
        .pop()
        .unwrap();
        let (_, c) = converged::light_with(
            method,
            &medium,
            &env,
            Component::Sun,
            &Effects::all(),
            2,
            &dirs,
            start,
            1e-3,
            200,
        );
        assert!(c.diverged && !c.usable && !c.converged, "{method:?}: {c:?}");
        assert!(c.problem.as_deref().unwrap_or_default().contains("diverged"), "{method:?}: {c:?}");
    }
}

#[test]
fn an_unconverged_solve_is_an_error_unless_allowed_and_then_recorded() {
    let dir = tempfile::tempdir().unwrap();
    let (input, output) = (dir.path().join("fog.vdb"), dir.path().join("lit.vdb"));
    write(&input, fog(5.0));
    let scene = dir.path().join("scene.toml");
    std::fs::write(
        &scene,
        common::PAPER_SCENE.replace("tolerance = 1e-3", "tolerance = 1e-6\nmax_iterations = 2"),
    )
    .unwrap();
    let args =
        ["light", input.to_str().unwrap(), output.to_str().unwrap(), "--scene", scene.to_str().unwrap()];
    let mut converged = args.to_vec();
    converged.extend(["--mode", "converged"]);
    let o = cumulus(&converged);
    assert_clean_failure(&o, &["did not converge", "2 iterations", "estimated error", "tolerance 1e-6"]);
    assert!(!output.exists());

    converged.extend(["--allow-unconverged", "--json"]);
    let o = cumulus(&converged);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(report["light_converged"], false);
    let info = vdb::inspect(&output, false).unwrap();
    assert_eq!(info.metadata.get("light_converged"), Some(&Meta::Bool(false)));

    // The same through a scene key.
    std::fs::write(
        &scene,
        common::PAPER_SCENE
            .replace("tolerance = 1e-3", "tolerance = 1e-6\nmax_iterations = 2\nallow_unconverged = true"),
    )
    .unwrap();
    converged.retain(|a| *a != "--allow-unconverged");
    let o = cumulus(&converged);
    assert!(o.status.success(), "{}", stderr(&o));

    // A converged solve says so (the default scene: up to 200 iterations).
    let o = cumulus(&[
        "light",
        input.to_str().unwrap(),
        output.to_str().unwrap(),
        "--mode",
        "converged",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let report: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(report["light_converged"], true);
}

#[test]
fn any_finite_density_gives_finite_light_in_both_modes() {
    let mut scene = Scene::default_scene();
    scene.lighting.directions = 16;
    for sigma in [3e38f32, f32::MAX, 1e30, 1e-30] {
        // All of it, and one voxel in a thin fog.
        for grid in [ScalarGrid::from_vec([6, 5, 4], 2.0, [0.0; 3], vec![sigma; 120]).unwrap(), fog(sigma)] {
            for (mode, albedo) in
                [(LightMode::Fast, 0.99999), (LightMode::Converged, 0.9), (LightMode::Converged, 0.99999)]
            {
                scene.lighting.mode = mode;
                scene.lighting.albedo = albedo;
                let settings = light::Settings::from_scene(&scene);
                let lit = match light::light(&grid, &settings) {
                    Ok(lit) => lit,
                    // Light trapped in opaque voxels of albedo near 1 hops from
                    // voxel to voxel for ever: the solve may be stopped as
                    // diverging, with the documented advice, never written.
                    Err(e) if albedo > 0.999 && sigma > 1e29 && format!("{e:#}").contains("diverged") => {
                        assert!(format!("{e:#}").contains("use mode fast"), "{e:#}");
                        continue;
                    }
                    Err(e) => panic!("σt {sigma} {mode:?} albedo {albedo}: {e:#}"),
                };
                for g in lit.grids(&grid).unwrap() {
                    let grid::GridData::Scalar(data) = &g.data else { panic!("{} is not scalar", g.name) };
                    let bad = data.data().iter().position(|v| !v.is_finite());
                    assert_eq!(bad, None, "σt {sigma}, {mode:?}: grid {} is not finite", g.name);
                }
            }
        }
    }
}

#[test]
fn a_non_finite_density_is_refused_naming_the_input_grid_and_voxel() {
    let dir = tempfile::tempdir().unwrap();
    let (input, output) = (dir.path().join("fog.vdb"), dir.path().join("lit.vdb"));
    for bad in [f32::NAN, f32::INFINITY] {
        let mut g = fog(1.0);
        g.set(2, 1, 0, bad);
        vdb::write(
            &input,
            &[NamedGrid::fog("smoke", g)],
            &Metadata::new(),
            &WriteOptions { allow_nonfinite: true, ..Default::default() },
        )
        .unwrap();
        let o = cumulus(&["light", input.to_str().unwrap(), output.to_str().unwrap(), "--grid", "smoke"]);
        assert_clean_failure(&o, &["fog.vdb", "grid 'smoke'", "voxel (2, 1, 0)"]);
        assert!(!stderr(&o).contains("sh_0"));
    }
}

#[test]
fn the_preview_of_an_extreme_density_stays_near_the_ray_marched_reference() {
    // σt 1e30 in one voxel: the preview's X-ray sum peaked at 1.5e25 where
    // the exact transmittance gives 0.45.
    let dir = tempfile::tempdir().unwrap();
    let input = dir.path().join("fog.vdb");
    write(&input, fog(1e30));
    let out = dir.path().join("p.exr");
    let o = cumulus(&[
        "render",
        input.to_str().unwrap(),
        "-o",
        out.to_str().unwrap(),
        "--reference",
        "--size",
        "32x32",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    let max = r["reference_difference"]["max_abs"].as_f64().unwrap();
    assert!(max.is_finite() && max < 1.0, "preview vs reference: max difference {max}");
}
