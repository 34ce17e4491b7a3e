//! Hard numerical cases through every stage (docs/conventions.md, Numerical
//! hard cases): each density grid is lit (fast and converged), made a render
//! cloud, rendered by the Fourier preview and the ray-marched reference, and
//! written to a `.vdb` and read back; each lattice is simulated. Everything
//! must come out finite, non-negative where it is a radiance or an amount,
//! and bounded, or be refused with an error that names the problem.

mod common;

use anyhow::{ensure, Context, Result};
use cumulus::grid::{GridData, NamedGrid, ScalarGrid};
use cumulus::light::{self, IncidentLight, Settings};
use cumulus::render::camera::Camera;
use cumulus::render::cloud::Cloud;
use cumulus::render::picture::Frame;
use cumulus::render::spectrum::Plans;
use cumulus::render::{fourier, preview, ray_march};
use cumulus::scene::{LightMode, Scene};
use cumulus::vdb::{self, WriteOptions};

/// The built-in scene's light and camera with a small image and few
/// directions, so that a case lights and renders in well under a second.
fn small_scene() -> Scene {
    let mut s = Scene::default_scene();
    s.camera.image = [32, 32];
    s.lighting.directions = 32;
    s
}

fn settings(scene: &Scene, mode: LightMode) -> Settings {
    let mut s = Settings::from_scene(scene);
    s.mode = mode;
    s
}

fn grid(dims: [usize; 3], voxel_size: f64, value: f32) -> ScalarGrid {
    let n = dims.iter().product();
    ScalarGrid::from_vec(dims, voxel_size, [0.0; 3], vec![value; n]).unwrap()
}

/// A 5³ grid of clear air with one voxel in the middle.
fn one_voxel_in_clear_air(sigma_t: f32) -> ScalarGrid {
    let mut g = grid([5, 5, 5], 1.0, 0.0);
    g.set(2, 2, 2, sigma_t);
    g
}

/// A 5³ fog of optical depth 2 per voxel: thick enough (τ ≈ 10 across) that
/// multiple scattering matters, small enough to converge quickly.
fn fog() -> ScalarGrid {
    grid([5, 5, 5], 0.5, 4.0)
}

/// The largest radiance a physically lit pixel can have, per channel
/// maximum, for the scene's light and camera.
///
/// A medium that does not emit sends towards the eye at most what falls on
/// it. The irradiance at any point is at most the sun's (intensity × its
/// brightest channel), plus the sky's from one hemisphere (π × its
/// brightest radiance), plus the ground's from the other (π × its radiance,
/// ground albedo / π × what the ground receives, itself at most the sun's
/// and the sky's). Multiply scattered light leaves a cloud like a white
/// Lambertian reflector at most, E/π; singly scattered sunlight leaves with
/// at most E·p_HG(g, μ) for this camera's scattering angle (the camera
/// looks along +y, 107° from the sun, far from any forward peak). The factor
/// 4 is the margin for what the SH bands ring and a slab seen edge-on
/// gathers; past it something has gone wrong, not merely inaccurate.
fn physical_bound(scene: &Scene, settings: &Settings, camera: &Camera) -> f32 {
    use std::f32::consts::PI;
    let max3 = |c: [f64; 3]| c.iter().cloned().fold(0.0f64, f64::max) as f32;
    let sun = scene.sun.intensity as f32 * max3(scene.sun.color);
    let sky = max3(scene.sky.zenith).max(max3(scene.sky.horizon));
    let ground = scene.ground.albedo as f32 / PI * (sun + PI * sky);
    let irradiance = sun + PI * sky + PI * ground;
    let mu = settings.sun.dot(camera.direction);
    let single = cumulus::light::model::henyey_greenstein(settings.g, mu);
    max3(scene.camera.background) + 4.0 * irradiance * (1.0 / PI).max(single)
}

/// One view of a lit cloud by both renderers.
struct View {
    camera: Camera,
    fourier: Frame,
    reference: Frame,
    /// The bound the reference's pixels are held to ([`physical_bound`]).
    bound: f32,
    /// The preview's own clamp over the background (see [`every_stage`]).
    fourier_bound: f32,
}

/// What every stage made of one density grid in one lighting mode.
struct Stages {
    lit: IncidentLight,
    cloud: Cloud,
    /// The scene's camera first, then the extra views asked for.
    views: Vec<View>,
}

/// Checks the light stage's result on `density`: every coefficient finite,
/// the mean radiance (coefficient 0) and the sun's transmittance in range,
/// and the in-scattered light (clamped at 0 by `Lit::in_scattered`,
/// docs/conventions.md, Spherical harmonics) finite and non-negative.
fn check_light(case: &str, density: &ScalarGrid, lit: &IncidentLight) -> Result<()> {
    let r = &lit.report;
    ensure!(
        r.worst_negative_lobe.is_finite() && r.worst_negative_lobe <= 0.0,
        "{case}: worst negative lobe {}",
        r.worst_negative_lobe
    );
    for g in lit.grids(density)? {
        let GridData::Scalar(data) = &g.data else { anyhow::bail!("{case}: grid {} is not scalar", g.name) };
        if let Some(n) = data.data().iter().position(|v| !v.is_finite()) {
            anyhow::bail!("{case}: grid {} is not finite at voxel {:?}", g.name, data.coords(n));
        }
        // Only the mean radiance has a sign; the higher coefficients of a
        // non-negative function may be negative.
        let (lo, hi) = if g.name == "sun_transmittance" {
            (0.0, 1.0)
        } else if g.name.ends_with("sh_0") {
            (0.0, f32::MAX)
        } else {
            (f32::MIN, f32::MAX)
        };
        if let Some(n) = data.data().iter().position(|v| !(lo..=hi).contains(v)) {
            anyhow::bail!(
                "{case}: grid {} is {} at voxel {:?}, outside {lo}..={hi}",
                g.name,
                data.data()[n],
                data.coords(n)
            );
        }
    }
    let truncation = lit.settings.truncation();
    let views = cumulus::light::sh::Quadrature::fibonacci(16).directions;
    // Every voxel of the small grids; a sample of the large ones.
    let step = (density.len() / 2000).max(1);
    for (component, l) in &lit.components {
        ensure!(
            l.tau_sun.iter().all(|t| !t.is_nan() && *t >= 0.0),
            "{case}: a negative or NaN optical depth to the sun ({})",
            component.name()
        );
        for cell in (0..density.len()).step_by(step) {
            for &d in &views {
                let j = l.in_scattered(cell, d, &truncation);
                ensure!(
                    j.is_finite() && j >= 0.0,
                    "{case}: in-scattered {} light {j} at voxel {:?} towards {d}",
                    component.name(),
                    density.coords(cell)
                );
            }
        }
    }
    Ok(())
}

/// Checks a frame: finite, non-negative radiance no larger than `bound`, and
/// a finite, non-negative optical depth.
fn check_frame(what: &str, frame: &Frame, bound: f32) -> Result<()> {
    for (n, (rgb, tau)) in frame.rgb.iter().zip(&frame.tau).enumerate() {
        let (x, row) = (n % frame.width, n / frame.width);
        ensure!(
            rgb.iter().all(|v| v.is_finite() && (0.0..=bound).contains(v)),
            "{what}: pixel ({x}, {row}) has radiance {rgb:?}, outside 0..={bound}"
        );
        ensure!(tau.is_finite() && *tau >= 0.0, "{what}: pixel ({x}, {row}) has optical depth {tau}");
    }
    Ok(())
}

/// Lights, renders and round-trips `density`; the light stage's error when
/// it refuses the grid. The renderers look through the scene's camera and
/// along each of `extra` (direction, up), with the scene's image size.
fn every_stage(
    case: &str,
    density: &ScalarGrid,
    scene: &Scene,
    settings: &Settings,
    extra: &[([f64; 3], [f64; 3])],
) -> Result<Stages> {
    let case = format!("{case} ({} light)", settings.mode.name());
    let lit = light::light(density, settings)?;
    check_light(&case, density, &lit)?;
    let cloud = Cloud::from_lighting("hard", density, &lit)?;
    let prepared = fourier::prepare(&cloud, &preview::settings(scene)).context("Fourier spectra")?;
    // The preview has no occlusion: through a dense cloud it sums light
    // that the cloud itself would hide, and clamps it to the most a voxel
    // can send towards any eye (`fourier::radiance_bound`, albedo × max J,
    // which counts the beam at the phase function's peak). That clamp over
    // the background is its documented bound.
    let clamp = prepared.radiance_bound.iter().cloned().fold(0.0, f32::max);
    ensure!(clamp.is_finite(), "{case}: the preview's radiance bound is {clamp}");
    let plans = Plans::default();
    let mut views = Vec::new();
    let mut cameras = vec![(scene.camera.direction, scene.camera.up)];
    cameras.extend_from_slice(extra);
    for (direction, up) in cameras {
        let mut s = scene.clone();
        (s.camera.direction, s.camera.up) = (direction, up);
        let camera = preview::scene_camera(&s, &[cloud.bounds()]);
        let what = format!("{case}, looking along {direction:?}");
        let bound = physical_bound(scene, settings, &camera);
        let background = camera.background.iter().cloned().fold(0.0, f32::max);
        let fourier_bound = background + clamp;
        let fourier = fourier::render(std::slice::from_ref(&prepared), &camera, &plans);
        check_frame(&format!("{what}: Fourier preview"), &fourier, fourier_bound)?;
        let reference =
            ray_march::render(std::slice::from_ref(&cloud), &camera, &ray_march::Settings::default());
        check_frame(&format!("{what}: ray-marched reference"), &reference, bound)?;
        views.push(View { camera, fourier, reference, bound, fourier_bound });
    }
    round_trip(&case, density, &lit, &views[0].camera, &views[0].reference)?;
    Ok(Stages { lit, cloud, views })
}

/// Writes the lit grid as `cumulus light` does, reads it back as the
/// renderers do and checks that the reference renders the same picture.
fn round_trip(case: &str, density: &ScalarGrid, lit: &IncidentLight, camera: &Camera, want: &Frame) -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("lit.vdb");
    let mut grids = vec![NamedGrid::fog("density", density.clone())];
    grids.extend(lit.grids(density)?);
    vdb::write(&path, &grids, &lit.metadata(), &WriteOptions::default())?;
    let back = match Cloud::from_file(&path) {
        Ok(c) => c,
        // An empty density has nothing to read back: refused by name.
        Err(e) if density.data().iter().all(|v| *v == 0.0) => {
            let msg = format!("{e:#}");
            ensure!(msg.contains("'density' has no active voxels"), "{case}: {msg}");
            return Ok(());
        }
        Err(e) => return Err(e.context(format!("{case}: reading {} back", path.display()))),
    };
    let got = ray_march::render(std::slice::from_ref(&back), camera, &ray_march::Settings::default());
    for (n, (a, b)) in got.rgb.iter().zip(&want.rgb).enumerate() {
        for ch in 0..3 {
            ensure!(
                (a[ch] - b[ch]).abs() <= 1e-4 * b[ch].abs().max(1.0),
                "{case}: read back, pixel {n} is {a:?}, written {b:?}"
            );
        }
    }
    Ok(())
}

/// Runs `every_stage` in both modes. The converged mode may refuse a grid,
/// but only with the light stage's documented message.
fn both_modes(
    case: &str,
    density: &ScalarGrid,
    scene: &Scene,
    extra: &[([f64; 3], [f64; 3])],
) -> Result<Vec<Stages>> {
    let mut out = Vec::new();
    for mode in [LightMode::Fast, LightMode::Converged] {
        let settings = settings(scene, mode);
        match every_stage(case, density, scene, &settings, extra) {
            Ok(s) => out.push(s),
            Err(e) if mode == LightMode::Converged => {
                let msg = format!("{e:#}");
                ensure!(
                    msg.contains("the converged lighting of the")
                        && ["diverged", "did not converge", "non-finite"].iter().any(|p| msg.contains(p))
                        && msg.contains("iterations"),
                    "{case}: the converged light failed without saying why: {msg}"
                );
                eprintln!("{case}: converged light refused: {msg}");
            }
            Err(e) => return Err(e.context(format!("{case}, {} light", mode.name()))),
        }
    }
    Ok(out)
}

fn report(case: &str, stages: &[Stages]) {
    for s in stages {
        let max = |f: &Frame| f.rgb.iter().flatten().cloned().fold(0.0, f32::max);
        for v in &s.views {
            eprintln!(
                "{case} {} along {:?}: reference max {:.4} (bound {:.2}), Fourier max {:.4} (bound {:.2})",
                s.lit.settings.mode.name(),
                v.camera.direction,
                max(&v.reference),
                v.bound,
                max(&v.fourier),
                v.fourier_bound
            );
        }
    }
}

#[test]
fn a_single_voxel_of_extinction_1e6_is_opaque_and_finite() -> Result<()> {
    let scene = small_scene();
    let density = one_voxel_in_clear_air(1e6);
    let stages = both_modes("σt 1e6 voxel", &density, &scene, &[])?;
    report("σt 1e6 voxel", &stages);
    ensure!(!stages.is_empty());
    let centre = density.index(2, 2, 2);
    for s in &stages {
        // Half a voxel of σt 1e6 (δ-M scaled by 1 − α·f ≥ 0.4) lies between
        // the voxel's centre and the sun.
        for (c, l) in &s.lit.components {
            if l.sun.is_some() {
                let t = (-l.tau_sun[centre]).exp();
                ensure!(t < 1e-30, "{}: transmittance to the sun at the voxel is {t}", c.name());
            }
        }
        // Some ray of each renderer crosses the voxel's centre region: there
        // nothing of the background gets through.
        let v = &s.views[0];
        for (what, f) in [("reference", &v.reference), ("Fourier", &v.fourier)] {
            let tau = f.tau.iter().cloned().fold(0.0, f32::max);
            ensure!((-tau).exp() < 1e-20, "{what}: the most opaque pixel lets e^-{tau} through");
        }
        ensure!(s.cloud.sigma_t.data().iter().all(|v| v.is_finite()));
    }
    Ok(())
}

#[test]
fn an_all_zero_grid_renders_the_background() -> Result<()> {
    let scene = small_scene();
    let density = grid([4, 4, 4], 1.0, 0.0);
    let stages = both_modes("all zero", &density, &scene, &[])?;
    ensure!(stages.len() == 2, "both modes light an empty grid");
    for s in &stages {
        ensure!(s.lit.report.active_voxels == 0);
        let v = &s.views[0];
        for f in [&v.reference, &v.fourier] {
            ensure!(f.tau.iter().all(|t| *t == 0.0), "optical depth without a cloud");
            ensure!(
                f.rgb.iter().all(|p| (0..3).all(|c| (p[c] - v.camera.background[c]).abs() <= 1e-6)),
                "an empty grid shows only the background"
            );
        }
    }
    Ok(())
}

#[test]
fn a_one_voxel_grid_is_lit_and_rendered() -> Result<()> {
    let scene = small_scene();
    let density = grid([1, 1, 1], 1.0, 2.0);
    let stages = both_modes("1-voxel grid", &density, &scene, &[])?;
    report("1-voxel grid", &stages);
    ensure!(stages.len() == 2);
    for s in &stages {
        let tau = s.views[0].reference.tau.iter().cloned().fold(0.0, f32::max);
        ensure!(tau > 0.0, "the voxel is seen");
    }
    Ok(())
}

#[test]
fn densities_near_1e_30_and_subnormal_are_clear_air() -> Result<()> {
    let scene = small_scene();
    for value in [1e-30f32, f32::MIN_POSITIVE, 1e-40, f32::from_bits(1)] {
        let case = format!("σt {value:e}");
        let density = grid([4, 4, 4], 1.0, value);
        let stages = both_modes(&case, &density, &scene, &[])?;
        ensure!(stages.len() == 2, "{case}: both modes light it");
        for s in &stages {
            // τ ≤ 4 voxels × 1e-30: the background, unchanged to f32 precision.
            let v = &s.views[0];
            for f in [&v.reference, &v.fourier] {
                ensure!(
                    f.rgb.iter().all(|p| (0..3).all(|c| (p[c] - v.camera.background[c]).abs() <= 1e-6)),
                    "{case}: a near-zero density changes the picture"
                );
            }
        }
    }
    Ok(())
}

#[test]
fn a_512_by_512_by_1_slab_is_lit_and_rendered() -> Result<()> {
    let mut scene = small_scene();
    scene.lighting.directions = 12;
    // An odd number of rows puts the middle row's rays in the slab's plane:
    // edge-on, through 512 voxels (τ = 256).
    scene.camera.image = [32, 33];
    let density = grid([512, 512, 1], 1.0, 0.5);
    let settings = settings(&scene, LightMode::Fast);
    let top = ([0.0, 0.0, -1.0], [0.0, 1.0, 0.0]);
    let s = every_stage("512x512x1 slab", &density, &scene, &settings, &[top])?;
    report("512x512x1 slab", std::slice::from_ref(&s));
    let edge_on = &s.views[0].reference;
    let middle = edge_on.tau[16 * edge_on.width..17 * edge_on.width].iter().cloned().fold(0.0, f32::max);
    ensure!(middle > 200.0, "edge-on, the middle row crosses the slab: τ {middle}");
    let from_above = &s.views[1].reference;
    ensure!(
        from_above.tau[from_above.tau.len() / 2] > 0.4,
        "from above, the slab's optical depth 0.5 is seen: {}",
        from_above.tau[from_above.tau.len() / 2]
    );
    Ok(())
}

#[test]
fn albedo_exactly_1_conserves_light_without_blowing_up() -> Result<()> {
    let mut scene = small_scene();
    scene.lighting.albedo = 1.0;
    let stages = both_modes("albedo 1", &fog(), &scene, &[])?;
    report("albedo 1", &stages);
    ensure!(!stages.is_empty());
    Ok(())
}

#[test]
fn phase_g_plus_0_99_stays_finite() -> Result<()> {
    let mut scene = small_scene();
    scene.lighting.phase_g = 0.99;
    let stages = both_modes("g +0.99", &fog(), &scene, &towards_and_away_from_the_sun(&scene))?;
    report("g +0.99", &stages);
    ensure!(!stages.is_empty());
    Ok(())
}

#[test]
fn phase_g_minus_0_99_stays_finite() -> Result<()> {
    let mut scene = small_scene();
    scene.lighting.phase_g = -0.99;
    let stages = both_modes("g -0.99", &fog(), &scene, &towards_and_away_from_the_sun(&scene))?;
    report("g -0.99", &stages);
    ensure!(!stages.is_empty());
    Ok(())
}

/// Views into the phase function's forward peak (looking towards the sun
/// through the cloud) and its backward one.
fn towards_and_away_from_the_sun(scene: &Scene) -> [([f64; 3], [f64; 3]); 2] {
    let sun = scene.sun.direction;
    [(sun, [0.0, 0.0, 1.0]), (sun.map(|c| -c), [0.0, 0.0, 1.0])]
}
