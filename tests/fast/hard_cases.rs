//! Hard numerical cases through every stage (docs/conventions.md, Numerical
//! hard cases): each density grid is lit (fast and converged), made a render
//! cloud, rendered by the Fourier preview and the ray-marched reference, and
//! written to a `.vdb` and read back; each lattice is simulated. Everything
//! must come out finite, non-negative where it is a radiance or an amount,
//! and bounded, or be refused with an error that names the problem.

use crate::common;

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

/// The largest radiance a pixel of the ray-marched reference may have, any
/// channel, for the scene's light and this camera.
///
/// A medium that does not emit sends towards the eye at most what falls on
/// it. The irradiance at any point is at most the sun's (intensity × its
/// brightest channel), plus the sky's from one hemisphere (π × its
/// brightest radiance), plus the ground's from the other (π × its radiance,
/// ground albedo / π × what the ground receives, itself at most the sun's
/// and the sky's): E. Singly scattered sunlight along a ray is at most
/// E·α·p_HG(g, μ)·∫σt·e^{−τ'} ds, μ the cosine between the camera's
/// direction and the sun's: the renderers scatter the beam with the exact
/// lobe but attenuate everything with the δ-M scaled depth τ' = s·τ
/// (docs/conventions.md, δ-M truncation: near the sun the peak is counted
/// twice), and ∫σt·e^{−sτ} ds ≤ 1/s; so at most E·p_HG(g, μ)/s. Multiply
/// scattered light, spread over all directions, leaves a cloud about as a
/// white Lambertian reflector's does, E/π. The factor 4 is the margin for
/// what that "about" hides (forward scattering sends more of it forwards)
/// and for SH ringing; past it something has gone wrong, not merely
/// become inaccurate.
fn physical_bound(scene: &Scene, settings: &Settings, camera: &Camera) -> f32 {
    use std::f32::consts::PI;
    let max3 = |c: [f64; 3]| c.iter().cloned().fold(0.0f64, f64::max) as f32;
    let sun = scene.sun.intensity as f32 * max3(scene.sun.color);
    let sky = max3(scene.sky.zenith).max(max3(scene.sky.horizon));
    let ground = scene.ground.albedo as f32 / PI * (sun + PI * sky);
    let irradiance = sun + PI * sky + PI * ground;
    let mu = settings.sun.dot(camera.direction);
    let s = settings.truncation().extinction_scale();
    let single = cumulus::light::model::henyey_greenstein(settings.g, mu) / s;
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

/// Renders and round-trips `density` lit as `lit`. The renderers look
/// through the scene's camera and along each of `extra` (direction, up),
/// with the scene's image size.
fn every_stage(
    case: &str,
    density: &ScalarGrid,
    scene: &Scene,
    lit: IncidentLight,
    extra: &[([f64; 3], [f64; 3])],
) -> Result<Stages> {
    let settings = &lit.settings;
    let case = format!("{case} ({} light)", settings.mode.name());
    check_light(&case, density, &lit)?;
    let cloud = Cloud::from_lighting("hard", density, &lit)?;
    let prepared = fourier::prepare(&cloud, &preview::settings(scene)).context("Fourier spectra")?;
    // The preview has no occlusion: through a dense cloud it sums light
    // that the cloud itself would hide, and clamps it to the most a voxel
    // can send towards any eye (`fourier::radiance_bound`, albedo × max J,
    // which counts the beam at the phase function's peak). That clamp over
    // the background is its documented bound.
    let clamp = prepared.iter().flat_map(|p| p.radiance_bound).fold(0.0, f32::max);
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
        let fourier = fourier::render(&prepared, &camera, &plans);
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
fn round_trip(
    case: &str,
    density: &ScalarGrid,
    lit: &IncidentLight,
    camera: &Camera,
    want: &Frame,
) -> Result<()> {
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

/// Lights `density` in both modes and runs [`every_stage`] on each. The
/// converged mode may refuse a grid, but only with the light stage's
/// documented message: what went wrong, after how many iterations, and
/// what to do.
fn both_modes(
    case: &str,
    density: &ScalarGrid,
    scene: &Scene,
    extra: &[([f64; 3], [f64; 3])],
) -> Result<Vec<Stages>> {
    let mut out = Vec::new();
    for mode in [LightMode::Fast, LightMode::Converged] {
        let lit = match light::light(density, &settings(scene, mode)) {
            Ok(lit) => lit,
            Err(e) if mode == LightMode::Converged => {
                let msg = format!("{e:#}");
                ensure!(
                    msg.contains("the converged lighting of the")
                        && ["diverged", "did not converge", "non-finite"].iter().any(|p| msg.contains(p))
                        && msg.contains("iterations")
                        && ["use mode fast", "raise lighting.max_iterations"].iter().any(|p| msg.contains(p)),
                    "{case}: the converged light failed without saying why: {msg}"
                );
                eprintln!("{case}: converged light refused: {msg}");
                continue;
            }
            Err(e) => return Err(e.context(format!("{case}: the fast light"))),
        };
        out.push(every_stage(case, density, scene, lit, extra)?);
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
    let centre = density.index(2, 2, 2);
    for s in &stages {
        // Half a voxel of σt 1e6 (δ-M scaled by 1 − α·f ≈ 0.49) lies
        // between the voxel's centre and the sun.
        for (c, l) in &s.lit.components {
            if l.sun.is_some() {
                let t = (-l.tau(centre)).exp();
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
    // edge-on, through 512 voxels (τ = 256 before the δ-M scaling).
    scene.camera.image = [32, 33];
    let density = grid([512, 512, 1], 1.0, 0.5);
    let settings = settings(&scene, LightMode::Fast);
    let top = ([0.0, 0.0, -1.0], [0.0, 1.0, 0.0]);
    let lit = light::light(&density, &settings)?;
    let s = every_stage("512x512x1 slab", &density, &scene, lit, &[top])?;
    report("512x512x1 slab", std::slice::from_ref(&s));
    // The renderers see the δ-M scaled σt.
    let scale = settings.truncation().extinction_scale();
    let edge_on = &s.views[0].reference;
    let middle = edge_on.tau[16 * edge_on.width..17 * edge_on.width].iter().cloned().fold(0.0, f32::max);
    let want = 0.5 * 512.0 * scale;
    ensure!((middle - want).abs() < 0.02 * want, "edge-on, the middle row: τ {middle}, not {want}");
    let from_above = &s.views[1].reference;
    let centre = from_above.tau[from_above.width * 16 + 16];
    let want = 0.5 * scale;
    ensure!((centre - want).abs() < 0.02 * want, "from above: τ {centre}, not {want}");
    Ok(())
}

#[test]
fn albedo_exactly_1_stays_finite_and_bounded() -> Result<()> {
    let mut scene = small_scene();
    scene.lighting.albedo = 1.0;
    let stages = both_modes("albedo 1", &fog(), &scene, &[])?;
    report("albedo 1", &stages);
    Ok(())
}

#[test]
fn phase_g_plus_0_99_stays_finite_and_bounded() -> Result<()> {
    let mut scene = small_scene();
    scene.lighting.phase_g = 0.99;
    let stages = both_modes("g +0.99", &fog(), &scene, &towards_and_away_from_the_sun(&scene))?;
    report("g +0.99", &stages);
    Ok(())
}

#[test]
fn phase_g_minus_0_99_stays_finite_and_bounded() -> Result<()> {
    let mut scene = small_scene();
    scene.lighting.phase_g = -0.99;
    let stages = both_modes("g -0.99", &fog(), &scene, &towards_and_away_from_the_sun(&scene))?;
    report("g -0.99", &stages);
    Ok(())
}

/// Views into the phase function's forward peak (looking towards the sun
/// through the cloud) and its backward one.
fn towards_and_away_from_the_sun(scene: &Scene) -> [([f64; 3], [f64; 3]); 2] {
    let sun = scene.sun.direction;
    [(sun, [0.0, 0.0, 1.0]), (sun.map(|c| -c), [0.0, 0.0, 1.0])]
}

// ---------------------------------------------------------------------------
// NaN and Inf: refused with the voxel named, by the library and the binary.

/// The fog with one bad voxel, away from every face and corner so that a
/// wrong index in the message would show.
fn fog_with(bad: f32) -> ScalarGrid {
    let mut g = fog();
    g.set(3, 1, 2, bad);
    g
}

#[test]
fn nan_and_inf_voxels_are_refused_by_the_light_stage_naming_the_voxel() -> Result<()> {
    let scene = small_scene();
    for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY] {
        for mode in [LightMode::Fast, LightMode::Converged] {
            let Err(e) = light::light(&fog_with(bad), &settings(&scene, mode)) else {
                anyhow::bail!("a density of {bad} was lit in {} mode", mode.name());
            };
            let msg = format!("{e:#}");
            ensure!(msg.contains("not finite") && msg.contains("voxel (3, 1, 2)"), "{bad}: {msg}");
        }
    }
    Ok(())
}

#[test]
fn nan_and_inf_voxels_are_not_written_to_a_vdb_unless_allowed() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("bad.vdb");
    for bad in [f32::NAN, f32::INFINITY] {
        let grids = [NamedGrid::fog("density", fog_with(bad))];
        let e = vdb::write(&path, &grids, &Default::default(), &WriteOptions::default())
            .err()
            .with_context(|| format!("a density of {bad} was written"))?;
        let msg = format!("{e:#}");
        ensure!(msg.contains("(3, 1, 2)") && msg.contains("density"), "{bad}: {msg}");
        ensure!(
            common::files_in(dir.path()).is_empty(),
            "a refused write left {:?}",
            common::files_in(dir.path())
        );
    }
    Ok(())
}

/// Writes the fog with a `bad` voxel as `density` of `path`, as another
/// tool could.
fn write_bad_vdb(path: &std::path::Path, bad: f32) -> Result<()> {
    let allow = WriteOptions { allow_nonfinite: true, ..Default::default() };
    vdb::write(path, &[NamedGrid::fog("density", fog_with(bad))], &Default::default(), &allow)
}

/// Runs the binary and checks that it failed cleanly (exit 1, an error
/// naming every part of `expect`, no panic) and wrote nothing into `dir`.
fn assert_refused(dir: &std::path::Path, args: &[&str], expect: &[&str]) {
    let before = common::files_in(dir);
    let o = common::cumulus(args);
    common::assert_clean_failure(&o, expect);
    assert_eq!(common::files_in(dir), before, "`cumulus {}` left files behind", args.join(" "));
}

#[test]
fn cumulus_light_refuses_a_vdb_with_nan_or_inf_naming_the_voxel() -> Result<()> {
    for bad in [f32::NAN, f32::INFINITY] {
        let dir = tempfile::tempdir()?;
        let input = dir.path().join("in.vdb");
        write_bad_vdb(&input, bad)?;
        let output = dir.path().join("lit.vdb");
        let args = ["light", input.to_str().unwrap(), output.to_str().unwrap()];
        assert_refused(dir.path(), &args, &["in.vdb", "grid 'density'", "not finite", "voxel (3, 1, 2)"]);
    }
    Ok(())
}

#[test]
fn a_scene_input_with_nan_or_inf_is_refused_naming_the_voxel_and_writes_nothing() -> Result<()> {
    // The paper's scene with the input in place of the simulation, asking
    // for every product of an input: density and light, a preview, a report.
    let head = &common::PAPER_SCENE[..common::PAPER_SCENE.find("[[output.vdb]]").unwrap()];
    let text = format!(
        "{}[input]\nvdb = \"in.vdb\"\n\n[[output.vdb]]\npath = \"out.vdb\"\ngrids = [\"density\", \"sh\"]\n\n\
         [[output.preview]]\npath = \"preview.png\"\n\n[output.report]\npath = \"report.json\"\n",
        head.replace("image = [512, 256]", "image = [32, 32]")
    );
    for bad in [f32::NAN, f32::INFINITY] {
        let dir = tempfile::tempdir()?;
        write_bad_vdb(&dir.path().join("in.vdb"), bad)?;
        let scene = dir.path().join("scene.toml");
        std::fs::write(&scene, &text)?;
        assert_refused(
            dir.path(),
            &["run", scene.to_str().unwrap()],
            &["in.vdb", "grid 'density'", "not finite", "voxel (3, 1, 2)"],
        );
    }
    Ok(())
}

#[test]
fn a_lit_vdb_with_a_nan_density_is_refused_by_the_renderers() -> Result<()> {
    // A lit file whose density another tool spoilt afterwards: the light is
    // fine, the density is not.
    let scene = small_scene();
    let density = fog();
    let lit = light::light(&density, &settings(&scene, LightMode::Fast))?;
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("lit.vdb");
    let mut grids = vec![NamedGrid::fog("density", fog_with(f32::NAN))];
    grids.extend(lit.grids(&density)?);
    vdb::write(
        &path,
        &grids,
        &lit.metadata(),
        &WriteOptions { allow_nonfinite: true, ..Default::default() },
    )?;
    let e = Cloud::from_file(&path).err().context("a NaN density became a render cloud")?;
    let msg = format!("{e:#}");
    ensure!(msg.contains("not finite") && msg.contains("voxel (3, 1, 2)"), "{msg}");
    let out = dir.path().join("preview.exr");
    let args = ["render", path.to_str().unwrap(), "-o", out.to_str().unwrap(), "--size", "32x32"];
    assert_refused(dir.path(), &args, &["lit.vdb", "not finite", "voxel (3, 1, 2)"]);
    Ok(())
}

// ---------------------------------------------------------------------------
// The simulation: small and degenerate lattices, saturated air, no
// viscosity, every coefficient at its stability bound.

/// The paper's one-cloud scene on a lattice of `size` 200 m cells, centred
/// on x = y = 0 as the paper's is, with the same bubbles.
fn lattice_scene(size: [usize; 3]) -> Scene {
    let centred = |n: usize| -100.0 * (n - 1) as f64;
    let origin = [centred(size[0]), centred(size[1]), 100.0];
    let text = common::PAPER_SCENE
        .replace("size = [128, 128, 64]", &format!("size = {size:?}"))
        .replace("voxel_size = 50.0 ", "voxel_size = 200.0")
        .replace("origin = [-3175.0, -3175.0, 25.0]", &format!("origin = {origin:?}"));
    Scene::parse(&text, ".".into()).unwrap()
}

/// Runs `steps` steps of `scene`'s simulation and checks after every step
/// that the state is finite, its water non-negative and within the water
/// budget, and its temperature and velocity within what the sources can
/// have put there (see below).
fn simulate_bounded(case: &str, scene: &Scene, steps: usize) -> Result<()> {
    scene.validate_values().with_context(|| format!("{case}: the scene is not valid"))?;
    let mut sim = cumulus::simulate::Simulation::new(scene, &scene.simulation.effects)?;
    let (sim_s, src) = (&scene.simulation, &scene.sources);
    let fold = |v: &[f32], f: fn(f32, f32) -> f32, start: f32| v.iter().cloned().fold(start, f);
    let (theta_lo, theta_hi) =
        (fold(&sim.profile.theta, f32::min, f32::MAX), fold(&sim.profile.theta, f32::max, f32::MIN));
    // Diffusion, mixing and the limited advection make no new extreme of θ
    // or of the water (docs/conventions.md, Stability of the lattice,
    // Advection); only the sources add, at most `heat` K and `vapor` g/kg
    // per cell and step, and condensation warms by `latent_heat` per g/kg
    // (evaporation cools as much). So no cell holds more water than the
    // wettest ambient layer plus all the sources' vapour, and a cell that
    // kept all the sources' heat and condensed that much water would still
    // lie inside this envelope; a blow-up leaves it within a few steps.
    let steps_f = steps as f32;
    let water = fold(&sim.profile.vapor, f32::max, 0.0) + steps_f * src.vapor as f32;
    let latent = sim_s.effect.phase_transition.latent_heat as f32 * water;
    let (lo, hi) = (theta_lo - latent, theta_hi + steps_f * src.heat as f32 + latent);
    // Buoyancy accelerates by at most `buoyancy` per K of excess over the
    // ambient air and the water's weight by `water_weight` per g/kg, each
    // step; viscosity, pressure and the projection damp rather than amplify
    // (the von Neumann bound) and advection moves velocity without making
    // new extremes, so the speed stays below the sum of the kicks. The
    // factor 4 is the margin for vorticity confinement, which adds ε·|ω|.
    let kick = sim_s.effect.buoyancy.buoyancy as f32 * (hi - theta_lo)
        + sim_s.effect.buoyancy.water_weight as f32 * water;
    let max_speed = 4.0 * steps_f * kick;
    let mut fastest = 0.0f32;
    sim.run(steps, |sim| {
        let st = &sim.state;
        let step = sim.step;
        for (n, v) in st.velocity.iter().enumerate() {
            let speed = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
            ensure!(
                speed.is_finite() && speed <= max_speed,
                "{case}: step {step}, cell {n}: speed {speed} (bound {max_speed})"
            );
            fastest = fastest.max(speed);
        }
        for (n, t) in st.theta.iter().enumerate() {
            ensure!((lo..=hi).contains(t), "{case}: step {step}, cell {n}: θ {t} outside {lo}..={hi}");
        }
        for (n, (v, w)) in st.vapor.iter().zip(&st.water).enumerate() {
            ensure!(
                (0.0..=water).contains(v) && (0.0..=water).contains(w),
                "{case}: step {step}, cell {n}: vapour {v}, cloud water {w} (bound {water})"
            );
        }
        let (total, budget) = (st.total_water(sim.dims), sim.water_initial + sim.water_injected);
        ensure!(
            (total - budget).abs() <= 1e-3 * budget.max(1.0),
            "{case}: step {step}: water {total} of a budget {budget}"
        );
        Ok(())
    })
    .with_context(|| format!("{case}: the simulation stopped"))?;
    eprintln!("{case}: fastest {fastest} cells/step (bound {max_speed}), θ within {lo}..={hi}");
    Ok(())
}

#[test]
fn a_4_cubed_lattice_simulates_finite_and_bounded() -> Result<()> {
    simulate_bounded("4³ lattice", &lattice_scene([4, 4, 4]), 300)?;
    Ok(())
}

#[test]
fn saturated_air_everywhere_simulates_finite_and_bounded() -> Result<()> {
    let mut scene = lattice_scene([16, 16, 16]);
    (scene.atmosphere.ground_humidity, scene.atmosphere.top_humidity) = (1.0, 1.0);
    simulate_bounded("saturated air", &scene, 150)?;
    Ok(())
}

#[test]
fn zero_viscosity_simulates_finite_and_bounded() -> Result<()> {
    // Nothing damps the flow: no viscosity and no pressure term, advection
    // and buoyancy alone.
    let mut scene = lattice_scene([16, 16, 16]);
    (
        scene.simulation.effect.viscosity_pressure.viscosity,
        scene.simulation.effect.viscosity_pressure.pressure,
    ) = (0.0, 0.0);
    simulate_bounded("zero viscosity", &scene, 150)?;
    Ok(())
}

/// The paper's scene on 16³ cells with every coefficient that has a
/// stability bound at it, the pressure at its bound for viscosity `kv`, and
/// the effects beyond the paper's that those coefficients drive.
fn at_the_bounds(kv: f64) -> Scene {
    use cumulus::scene::{SimEffect, MAX_VORTICITY};
    let mut scene = lattice_scene([16, 16, 16]);
    let s = &mut scene.simulation;
    // Explicit diffusion and viscosity are stable up to 1, the pressure
    // coefficient up to the bound the von Neumann analysis gives for the
    // viscosity (docs/conventions.md, Stability of the lattice), vorticity
    // confinement up to MAX_VORTICITY, the relaxations and the phase rate up
    // to 1 (the whole gap closed in one step).
    s.effect.viscosity_pressure.viscosity = kv;
    s.effect.viscosity_pressure.pressure = cumulus::scene::stability::max_stable_pressure(kv);
    (
        s.effect.diffusion.vapor_diffusion,
        s.effect.diffusion.thermal_diffusion,
        s.effect.phase_transition.phase_rate,
    ) = (1.0, 1.0, 1.0);
    (
        s.effect.vorticity_confinement.vorticity,
        s.effect.boundary_layer_mixing.boundary_layer_mixing,
        s.effect.wind.wind_relaxation,
    ) = (MAX_VORTICITY, 1.0, 1.0);
    s.effects.extend([
        SimEffect::BoundaryLayerMixing,
        SimEffect::Wind,
        SimEffect::VorticityConfinement,
        SimEffect::PressureProjection,
    ]);
    scene.atmosphere.wind = vec![[0.0, 0.0, 270.0], [2000.0, 5.0, 270.0]];
    scene
}

#[test]
fn every_coefficient_at_its_stability_bound_simulates_finite_and_bounded() -> Result<()> {
    // The pressure bound falls as the viscosity rises (0.445 at 0, 0.376 at
    // the default 0.2, 0 at 1): both ends and the default.
    for kv in [0.0, 0.2, 1.0] {
        let scene = at_the_bounds(kv);
        let case = format!(
            "viscosity {kv}, pressure {} and every other bound",
            scene.simulation.effect.viscosity_pressure.pressure
        );
        simulate_bounded(&case, &scene, 150)?;
        // Past the pressure bound the scene is refused, naming the key and
        // the bound.
        let mut past = scene.clone();
        past.simulation.effect.viscosity_pressure.pressure =
            (past.simulation.effect.viscosity_pressure.pressure * 1.02).max(0.01);
        let e = past
            .validate_values()
            .err()
            .with_context(|| format!("{case}: a pressure past its bound was accepted"))?;
        let msg = format!("{e:#}");
        ensure!(msg.contains("simulation.pressure") && msg.contains("stability bound"), "{case}: {msg}");
    }
    Ok(())
}
