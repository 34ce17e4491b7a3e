//! The light stage's physics: empty space, slab transmittance, energy
//! conservation, symmetry, the hard cases, and both modes against the Monte
//! Carlo reference.

use cumulus::grid::ScalarGrid;
use cumulus::light::accuracy::{self, AccuracySettings};
use cumulus::light::model::Component;
use cumulus::light::{self, sh, Effects, IncidentLight, Settings};
use cumulus::scene::LightMode;
use glam::Vec3;

fn settings(mode: LightMode) -> Settings {
    Settings {
        effects: Effects::all(),
        bands: 3,
        albedo: 0.9,
        g: 0.6,
        mode,
        directions: 64,
        tolerance: 1e-4,
        max_iterations: 400,
        allow_unconverged: false,
        // The solvers themselves, against references of the same medium.
        delta_m: false,
        threshold: 0.0,
        sun: Vec3::new(0.3, 0.2, 0.93).normalize(),
        sun_color: [1.0; 3],
        sky_zenith: [0.2; 3],
        sky_horizon: [0.4; 3],
        ground_albedo: 0.3,
        bake: light::path_traced::BakeSettings::default(),
    }
}

fn grid(dims: [usize; 3], f: impl Fn(usize, usize, usize) -> f32) -> ScalarGrid {
    let data = (0..dims.iter().product())
        .map(|n| f(n % dims[0], (n / dims[0]) % dims[1], n / (dims[0] * dims[1])))
        .collect();
    ScalarGrid::from_vec(dims, 1.0, [0.0; 3], data).unwrap()
}

/// A component's light on every voxel of the lattice (0 in clear air).
fn component(l: &IncidentLight, c: Component) -> light::Lit {
    let cells = l.report.dims.iter().product();
    l.components.iter().find(|(k, _)| *k == c).expect("component was lit").1.to_dense(cells)
}

fn coefficients(lit: &light::Lit, cell: usize) -> Vec<f32> {
    let mut c = vec![0.0; sh::coefficient_count(lit.bands)];
    lit.coefficients(cell, &mut c);
    c
}

#[test]
fn a_voxel_in_empty_space_sees_only_the_sun_the_sky_and_the_ground() {
    let s = settings(LightMode::Fast);
    let env = s.environment();
    let q = sh::Quadrature::fibonacci(s.directions);
    for mode in [LightMode::Fast, LightMode::Converged] {
        // One voxel of negligible density in the middle of clear air.
        let density = grid([5, 5, 5], |i, j, k| if (i, j, k) == (2, 2, 2) { 1e-9 } else { 0.0 });
        let lit = light::light(&density, &Settings { mode, ..s.clone() }).unwrap();
        let cell = 2 + 5 * (2 + 5 * 2);
        let grids = lit.grids(&density).unwrap();
        for c in [Component::Sun, Component::SkyZenith, Component::SkyHorizon] {
            let got = coefficients(&component(&lit, c), cell);
            // The written grids hold the same coefficients.
            let prefix = if c == Component::Sun { String::new() } else { format!("{}_", c.name()) };
            for (k, v) in got.iter().enumerate() {
                let g = grids.iter().find(|g| g.name == format!("{prefix}sh_{k}")).unwrap();
                let cumulus::grid::GridData::Scalar(data) = &g.data else { panic!() };
                assert_eq!(data.data()[cell], *v, "{c:?} sh_{k}");
            }
            // The background projected with the same directions, plus the
            // sun's delta T·Y(sun) with T = 1.
            let mut want = sh::project(s.bands, |w| env.background(c, w), &q);
            if c == Component::Sun {
                let mut y = vec![0.0; 9];
                sh::eval(3, s.sun, &mut y);
                want.iter_mut().zip(&y).for_each(|(a, b)| *a += b);
            }
            for (k, (a, b)) in got.iter().zip(&want).enumerate() {
                assert!((a - b).abs() < 1e-5, "{mode:?} {c:?} sh_{k}: {a} vs {b}");
            }
            // And the exact integral of the background, to the quadrature's accuracy.
            let exact = sh::project(s.bands, |w| env.background(c, w), &sh::Quadrature::exact(200));
            let delta = if c == Component::Sun { 0.282095 } else { 0.0 };
            assert!((got[0] - delta - exact[0]).abs() < 0.03 * exact[0].abs().max(0.01), "{c:?}");
        }
    }
}

/// The bake's sources, one by one: a voxel of negligible density in clear
/// air gets the sun's beam and every component's background (the ground
/// below, the sky above) by photons alone, each drawn from its hemisphere
/// by power: band 0 agrees with the exact projection within 4 estimated
/// standard errors + 0.5%, and every coefficient within 2.5% of band 0
/// (the higher ones have no error estimate of their own; over seeds 3–8
/// at this noise the worst is 1.14%). A factor 2 in the sky's or the
/// ground's weight would put band 0 20–70% off (their shares of it).
#[test]
fn the_path_traced_bake_of_a_voxel_in_clear_air_sees_the_sun_the_sky_and_the_ground() {
    let mut s = settings(LightMode::PathTraced);
    s.bake = light::path_traced::BakeSettings {
        noise: 0.0025,
        time_budget: 60.0,
        max_photons: 1 << 26,
        seed: 3,
        of: light::path_traced::NoiseOf::Components,
    };
    let env = s.environment();
    let density = grid([5, 5, 5], |i, j, k| if (i, j, k) == (2, 2, 2) { 1e-9 } else { 0.0 });
    let lit = light::light(&density, &s).unwrap();
    let cell = 2 + 5 * (2 + 5 * 2);
    for (n, c) in [Component::Sun, Component::SkyZenith, Component::SkyHorizon].into_iter().enumerate() {
        let got = coefficients(&component(&lit, c), cell);
        let mut want = sh::project(s.bands, |w| env.background(c, w), &sh::Quadrature::exact(200));
        if c == Component::Sun {
            let mut y = vec![0.0; 9];
            sh::eval(3, s.sun, &mut y);
            want.iter_mut().zip(&y).for_each(|(a, b)| *a += b);
        }
        let noise = lit.report.components[n].bake.as_ref().unwrap().noise;
        assert!(noise <= 0.0025, "{c:?}: noise {noise}");
        let band0 = want[0] as f64;
        assert!(
            (got[0] as f64 - band0).abs() <= (4.0 * noise + 0.005) * band0,
            "{c:?} band 0: {} vs exact {band0} (noise {noise})",
            got[0]
        );
        for (k, (a, b)) in got.iter().zip(&want).enumerate() {
            assert!(((a - b) as f64).abs() <= 0.025 * band0, "{c:?} sh_{k}: {a} vs exact {b}");
        }
    }
}

#[test]
fn transmittance_through_a_slab_is_exp_minus_tau() {
    // Albedo 0: the sun component is its beam alone, sh_0 = T·Y00.
    let dims = [6, 6, 10];
    let sigma = 0.7f32;
    let density = grid(dims, |_, _, _| sigma);
    for (sun, from_top) in [(Vec3::Z, true), (Vec3::NEG_Z, false)] {
        let s = Settings {
            albedo: 0.0,
            sun,
            effects: Effects { sky: false, ground: false, ..Effects::all() },
            ..settings(LightMode::Fast)
        };
        let lit = light::light(&density, &s).unwrap();
        let sun_lit = component(&lit, Component::Sun);
        for k in 0..dims[2] {
            let depth = if from_top { dims[2] - 1 - k } else { k };
            let tau = sigma * (depth as f32 + 0.5);
            let cell = 2 + 6 * (3 + 6 * k);
            let t = coefficients(&sun_lit, cell)[0] / 0.282_094_8;
            let want = (-tau).exp();
            assert!((t - want).abs() <= 1e-4 * want, "{sun:?} layer {k}: {t} vs {want}");
        }
    }
}

#[test]
fn albedo_one_in_a_uniform_light_field_creates_no_light() {
    // Sky zenith + horizon weights sum to 1 above the horizon, and a ground
    // of albedo 1 returns exactly 1 below it: unit radiance from every
    // direction. A conservative medium in that field changes nothing, so
    // the converged fluence must stay 4π everywhere.
    let density = grid([10, 10, 10], |i, j, k| {
        let d = Vec3::new(i as f32 - 4.5, j as f32 - 4.5, k as f32 - 4.5).length();
        if d < 4.0 {
            3.0
        } else {
            0.0
        }
    });
    let s = Settings {
        albedo: 1.0,
        ground_albedo: 1.0,
        effects: Effects { direct_sun: false, ..Effects::all() },
        sun: Vec3::new(0.0, 0.0, -1.0),
        tolerance: 1e-5,
        ..settings(LightMode::Converged)
    };
    let lit = light::light(&density, &s).unwrap();
    let (z, h) = (component(&lit, Component::SkyZenith), component(&lit, Component::SkyHorizon));
    let mut worst: f32 = 0.0;
    for n in 0..1000 {
        if density.data()[n] > 0.0 {
            let fluence = (4.0 * std::f32::consts::PI).sqrt() * (z.diffuse[9 * n] + h.diffuse[9 * n]);
            let rel = fluence / (4.0 * std::f32::consts::PI) - 1.0;
            worst = worst.max(rel.abs());
        }
    }
    println!("albedo 1, unit field: worst |fluence/4π − 1| = {worst:.2e}");
    assert!(worst < 5e-3, "light created or lost: {worst}");
    let c = lit.report.components[0].convergence.as_ref().unwrap();
    assert!(c.converged, "{c:?}");
}

#[test]
fn a_symmetric_scene_lights_symmetrically() {
    // Sun straight down onto a sphere: mirror images in x and y agree.
    let n = 9;
    let density = grid([n; 3], |i, j, k| {
        let d = Vec3::new(i as f32 - 4.0, j as f32 - 4.0, k as f32 - 4.0).length();
        (2.0 - 0.5 * d).max(0.0)
    });
    let q = sh::Quadrature::exact(12);
    for mode in [LightMode::Fast, LightMode::Converged] {
        let s = Settings {
            sun: Vec3::Z,
            directions: q.directions.len(),
            effects: Effects { sky: false, ground: false, ..Effects::all() },
            ..settings(mode)
        };
        let lit = light::light(&density, &s).unwrap();
        let sun = component(&lit, Component::Sun);
        let at = |i: usize, j: usize, k: usize| sun.diffuse[9 * (i + n * (j + n * k))];
        let mut worst: f32 = 0.0;
        let peak = (0..n * n * n).map(|c| sun.diffuse[9 * c]).fold(0.0, f32::max);
        for k in 0..n {
            for j in 0..n {
                for i in 0..n {
                    worst = worst.max((at(i, j, k) - at(n - 1 - i, j, k)).abs() / peak);
                    worst = worst.max((at(i, j, k) - at(i, n - 1 - j, k)).abs() / peak);
                }
            }
        }
        println!("{mode:?}: worst mirror asymmetry of sh_0 = {worst:.2e} of the peak");
        assert!(worst < 0.03, "{mode:?}: {worst}");
    }
}

#[test]
fn hard_cases_stay_finite_and_non_negative() {
    let sphere = |n: usize, sigma: f32| {
        grid([n; 3], move |i, j, k| {
            let c = (n as f32 - 1.0) / 2.0;
            let d = Vec3::new(i as f32 - c, j as f32 - c, k as f32 - c).length();
            if d <= 0.4 * n as f32 {
                sigma
            } else {
                0.0
            }
        })
    };
    let cases: Vec<(&str, ScalarGrid, Settings)> = vec![
        ("g = 0", sphere(8, 1.0), Settings { g: 0.0, ..settings(LightMode::Fast) }),
        ("g = 0.99", sphere(8, 1.0), Settings { g: 0.99, ..settings(LightMode::Fast) }),
        ("albedo 1", sphere(8, 2.0), Settings { albedo: 1.0, ..settings(LightMode::Fast) }),
        ("tau 1e4 per voxel", sphere(8, 1e4), Settings { albedo: 1.0, ..settings(LightMode::Fast) }),
        (
            "grazing sun",
            sphere(8, 1.0),
            Settings { sun: Vec3::new(1.0, 0.0, 1e-3).normalize(), ..settings(LightMode::Fast) },
        ),
        ("sun along +z", sphere(8, 1.0), Settings { sun: Vec3::Z, ..settings(LightMode::Fast) }),
        ("sun along -z", sphere(8, 1.0), Settings { sun: Vec3::NEG_Z, ..settings(LightMode::Fast) }),
        ("empty grid", grid([6, 6, 6], |_, _, _| 0.0), settings(LightMode::Fast)),
        ("one voxel", grid([1, 1, 1], |_, _, _| 2.0), settings(LightMode::Fast)),
        (
            "cloud touching the border",
            grid([6, 7, 5], |i, _, _| if i < 3 { 2.0 } else { 0.0 }),
            settings(LightMode::Fast),
        ),
    ];
    for (name, density, s) in cases {
        for mode in [LightMode::Fast, LightMode::Converged] {
            let s = Settings { mode, max_iterations: 60, ..s.clone() };
            let lit = light::light(&density, &s).unwrap_or_else(|e| panic!("{name}: {e:#}"));
            let views = sh::Quadrature::fibonacci(32);
            for (c, l) in &lit.components {
                for n in 0..density.data().len() {
                    let coeffs = coefficients(l, n);
                    assert!(
                        coeffs.iter().all(|v| v.is_finite()),
                        "{name} {mode:?} {c:?} cell {n}: {coeffs:?}"
                    );
                    assert!(coeffs[0] >= 0.0, "{name} {mode:?} {c:?} cell {n}: c00 = {}", coeffs[0]);
                    for d in &views.directions {
                        let j = l.in_scattered(n, *d, &s.truncation());
                        assert!(j.is_finite() && j >= 0.0, "{name} {mode:?} {c:?} cell {n}: J = {j}");
                    }
                }
            }
            println!(
                "{name} ({mode:?}): worst negative lobe {:.1}% of its voxel's peak",
                100.0 * lit.report.worst_negative_lobe
            );
        }
    }
}

#[test]
fn converged_is_closer_to_monte_carlo_than_fast_and_both_within_their_bounds() {
    // Test-sized: 10³ spheres, every other voxel, 2048 paths (the full-size
    // figures come from `cumulus light-accuracy`). Measured at this size:
    // converged fluence error 0.11 / 0.06 / 0.21 (thin / medium / thick;
    // the reference's own noise 0.10 / 0.05 / 0.04), fast 0.22 / 0.24 /
    // 0.51. The bounds leave room for the reference's noise, not for a
    // method that got worse.
    let s = AccuracySettings { size: 10, stride: 2, paths: 2048, ..Default::default() };
    let results = accuracy::run(&s).unwrap();
    print!("{}", accuracy::to_text(&s, &results));
    for c in &results {
        let (fast, conv) = (&c.methods[0], &c.methods[1]);
        let (fast_bound, conv_bound) = match c.cloud {
            "thin" => (0.35, 0.2),
            "medium" => (0.35, 0.12),
            _ => (0.65, 0.3),
        };
        assert!(conv.fluence < conv_bound, "{}: converged fluence error {}", c.cloud, conv.fluence);
        assert!(fast.fluence < fast_bound, "{}: fast fluence error {}", c.cloud, fast.fluence);
        assert!(conv.fluence < fast.fluence, "{}: converged should beat fast", c.cloud);
        assert!(conv.in_scattered[1] < 0.3, "{}: converged J across {}", c.cloud, conv.in_scattered[1]);
    }
}

#[test]
fn clear_air_around_a_cloud_does_not_change_its_light() {
    // The same sphere in a 12³ grid and cropped to its 10³ box (what reading
    // a .vdb's active box does): the light inside must agree.
    let full = accuracy::sphere(12, 6.0);
    let crop = grid([10; 3], |i, j, k| full.data()[(i + 1) + 12 * ((j + 1) + 12 * (k + 1))]);
    assert_eq!(
        full.data().iter().filter(|v| **v > 0.0).count(),
        crop.data().iter().filter(|v| **v > 0.0).count()
    );
    for mode in [LightMode::Fast, LightMode::Converged] {
        let s =
            Settings { effects: Effects { sky: false, ground: false, ..Effects::all() }, ..settings(mode) };
        let (a, b) = (light::light(&full, &s).unwrap(), light::light(&crop, &s).unwrap());
        let (a, b) = (component(&a, Component::Sun), component(&b, Component::Sun));
        let mut worst: f32 = 0.0;
        for n in 0..1000 {
            if crop.data()[n] > 0.0 {
                let (i, j, k) = (n % 10 + 1, (n / 10) % 10 + 1, n / 100 + 1);
                let (x, y) = (a.diffuse[9 * (i + 12 * (j + 12 * k))], b.diffuse[9 * n]);
                worst = worst.max((x - y).abs() / x.abs().max(1e-6));
            }
        }
        println!("{mode:?}: worst relative difference of sh_0, full grid vs cropped: {worst:.2e}");
        assert!(worst < 5e-3, "{mode:?}: {worst}");
    }
}

#[test]
fn the_converged_modes_error_estimate_is_honest() {
    // Stopped at 1e-3, the result must be within a few times its own
    // estimated error of the same iteration run to 1e-7 — albedo near 1,
    // where the change per iteration understates the error most.
    let density = accuracy::sphere(10, 20.0);
    let base = Settings {
        albedo: 0.99,
        effects: Effects { sky: false, ground: false, ..Effects::all() },
        max_iterations: 2000,
        ..settings(LightMode::Converged)
    };
    let loose = light::light(&density, &Settings { tolerance: 1e-3, ..base.clone() }).unwrap();
    let tight = light::light(&density, &Settings { tolerance: 1e-7, ..base }).unwrap();
    let (a, b) = (component(&loose, Component::Sun), component(&tight, Component::Sun));
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for n in 0..1000 {
        let (x, y) = (a.diffuse[9 * n] as f64, b.diffuse[9 * n] as f64);
        num += (x - y) * (x - y);
        den += y * y;
    }
    let error = (num / den).sqrt();
    let c = loose.report.components[0].convergence.clone().unwrap();
    let t = tight.report.components[0].convergence.clone().unwrap();
    println!("stopped at {c:?}\ntight {t:?}\nactual error {error:.2e}");
    assert!(c.converged && t.converged);
    assert!(error < 2.0 * c.estimated_error.max(1e-3), "actual {error} vs estimated {}", c.estimated_error);
}

/// The path-traced bake with a fixed photon count (the noise target set
/// out of reach), so that it is reproducible and quick.
fn baked(density: &ScalarGrid, seed: u64, photons: u64, albedo: f32, g: f32) -> IncidentLight {
    let mut s = settings(LightMode::PathTraced);
    s.bands = 2;
    (s.albedo, s.g) = (albedo, g);
    s.bake = light::path_traced::BakeSettings {
        noise: 1e-4,
        time_budget: 120.0,
        max_photons: photons,
        seed,
        ..Default::default()
    };
    light::light(density, &s).unwrap()
}

fn ball(n: usize, sigma: f32) -> ScalarGrid {
    let c = (n as f32 - 1.0) / 2.0;
    grid([n; 3], |i, j, k| {
        let r = ((i as f32 - c).powi(2) + (j as f32 - c).powi(2) + (k as f32 - c).powi(2)).sqrt();
        if r <= c - 0.5 {
            sigma
        } else {
            0.0
        }
    })
}

/// Integer tallies make the bake's sums exact in any order: one thread and
/// two give the same bits.
#[test]
fn the_path_traced_bake_is_bit_identical_on_one_and_two_threads() {
    let density = ball(10, 0.8);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| baked(&density, 3, 8 * 4096, 0.99, 0.85))
    };
    let (one, two) = (run(1), run(2));
    for ((c1, a), (c2, b)) in one.components.iter().zip(&two.components) {
        assert_eq!(c1, c2);
        assert!(a.diffuse == b.diffuse, "{c1:?}: the tallies differ between 1 and 2 threads");
        assert!(a.diffuse.iter().all(|v| v.is_finite()));
    }
    let r = one.report.components[0].bake.as_ref().unwrap();
    assert_eq!(r.photons, 8 * 4096);
    assert_eq!(r.stopped_by, "photons");
}

/// Forward light tracing (the bake) and backward path tracing (the Monte
/// Carlo reference) estimate the same light of the same medium: the sun's
/// diffuse fluence, √(4π)·c₀, averaged over the cloud's voxels (every
/// second one per axis), agrees within both estimates' noise + 1%.
/// `PT_PHOTONS` sets the bake's photons (default 64 batches of 4096).
#[test]
fn the_path_traced_bake_agrees_with_the_backward_monte_carlo_reference() {
    use cumulus::light::model::Medium;
    use cumulus::light::monte_carlo::{self, ReferenceSettings};
    let density = ball(12, 1.0);
    let photons: u64 = std::env::var("PT_PHOTONS").ok().and_then(|v| v.parse().ok()).unwrap_or(64 * 4096);
    let lit = baked(&density, 11, photons, 0.99, 0.85);
    let sun = component(&lit, Component::Sun);
    let s = settings(LightMode::PathTraced);
    let medium =
        Medium { sigma_t: density.data(), dims: density.dims(), voxel_size: 1.0, albedo: 0.99, g: 0.85 };
    let cells: Vec<[usize; 3]> = (0..12 * 12 * 12)
        .map(|n| [n % 12, (n / 12) % 12, n / 144])
        .filter(|c| c.iter().all(|v| v % 2 == 0) && density.data()[c[0] + 12 * (c[1] + 12 * c[2])] > 0.0)
        .collect();
    let refs = monte_carlo::trace(
        &medium,
        &s.environment(),
        Component::Sun,
        &cells,
        &[],
        &ReferenceSettings { paths: 2000, seed: 5, max_events: 100_000 },
    );
    let k = sh::coefficient_count(2);
    let n = cells.len() as f64;
    let baked: Vec<f64> = cells
        .iter()
        .map(|c| {
            (4.0 * std::f64::consts::PI).sqrt() * sun.diffuse[k * (c[0] + 12 * (c[1] + 12 * c[2]))] as f64
        })
        .collect();
    let mean_baked = baked.iter().sum::<f64>() / n;
    let mean_ref = refs.iter().map(|r| r.fluence as f64).sum::<f64>() / n;
    let sd_ref = refs.iter().map(|r| (r.fluence_stderr as f64).powi(2)).sum::<f64>().sqrt() / n;
    let noise = lit.report.components[0].bake.as_ref().unwrap().noise;
    let sd_baked = noise * mean_baked / n.sqrt();
    println!(
        "{} voxels: bake {mean_baked:.4} ± {sd_baked:.4}, reference {mean_ref:.4} ± {sd_ref:.4} ({:+.2}%)",
        cells.len(),
        100.0 * (mean_baked / mean_ref - 1.0)
    );
    let sd = (sd_ref * sd_ref + sd_baked * sd_baked).sqrt();
    assert!(
        (mean_baked - mean_ref).abs() <= 3.0 * sd + 0.01 * mean_ref,
        "bake {mean_baked} vs reference {mean_ref} (σ {sd})"
    );
}

/// The noise the bake reports is the noise it has: over 8 seeds, each
/// seed's band 0 departs from the seeds' mean by about the estimate.
#[test]
fn the_path_traced_noise_estimate_is_honest_over_seeds() {
    let density = ball(10, 1.5);
    let runs: Vec<IncidentLight> =
        (0..8).map(|seed| baked(&density, 100 + seed, 16 * 4096, 0.99, 0.85)).collect();
    let k = sh::coefficient_count(2);
    let cells: Vec<usize> = (0..1000).filter(|&n| density.data()[n] > 0.0).collect();
    let band0 = |r: &IncidentLight, n: usize| component(r, Component::SkyZenith).diffuse[k * n] as f64;
    let mut sum_sq = 0.0;
    let mut count = 0.0;
    for &n in &cells {
        let mean = runs.iter().map(|r| band0(r, n)).sum::<f64>() / runs.len() as f64;
        for r in &runs {
            sum_sq += ((band0(r, n) - mean) / mean).powi(2) * runs.len() as f64 / (runs.len() - 1) as f64;
            count += 1.0;
        }
    }
    let actual = (sum_sq / count).sqrt();
    let estimated: f64 = (runs
        .iter()
        .map(|r| {
            r.report
                .components
                .iter()
                .find(|c| c.component == "sky_zenith")
                .unwrap()
                .bake
                .as_ref()
                .unwrap()
                .noise
                .powi(2)
        })
        .sum::<f64>()
        / runs.len() as f64)
        .sqrt();
    println!("relative noise of band 0: actual {actual:.4}, estimated {estimated:.4}");
    // The estimate is taken over the voxels deeper than one optical depth,
    // the spread here over every cloud voxel: they agree within a factor.
    assert!(estimated > 0.5 * actual && estimated < 2.0 * actual, "actual {actual}, estimated {estimated}");
}

/// The hard cases: albedo 1, g ±0.99, σt 1e30, one voxel, an empty grid, a
/// cloud filling the grid to every face: finite, non-negative band 0, and
/// no bake past its budget.
#[test]
fn the_path_traced_bake_stays_finite_on_the_hard_cases() {
    let cases: Vec<(&str, ScalarGrid, f32, f32)> = vec![
        ("albedo 1", ball(8, 2.0), 1.0, 0.85),
        ("g 0.99", ball(8, 2.0), 0.99, 0.99),
        ("g -0.99", ball(8, 2.0), 0.99, -0.99),
        ("sigma 1e30", ball(6, 1e30), 1.0, 0.85),
        ("one voxel", grid([3; 3], |i, j, k| if (i, j, k) == (1, 1, 1) { 5.0 } else { 0.0 }), 0.99, 0.85),
        ("empty", grid([4; 3], |_, _, _| 0.0), 0.99, 0.85),
        ("every face", grid([5; 3], |_, _, _| 3.0), 0.99, 0.85),
    ];
    for (what, density, albedo, g) in cases {
        let mut s = settings(LightMode::PathTraced);
        s.bands = 2;
        (s.albedo, s.g) = (albedo, g);
        s.bake = light::path_traced::BakeSettings {
            noise: 0.05,
            time_budget: 2.0,
            max_photons: 1 << 20,
            seed: 1,
            ..Default::default()
        };
        let t = std::time::Instant::now();
        let lit = light::light(&density, &s).unwrap_or_else(|e| panic!("{what}: {e:#}"));
        let seconds = t.elapsed().as_secs_f64();
        let k = sh::coefficient_count(2);
        for (c, l) in &lit.components {
            assert!(l.diffuse.iter().all(|v| v.is_finite()), "{what}, {c:?}: not finite");
            assert!(l.diffuse.iter().step_by(k).all(|v| *v >= 0.0), "{what}, {c:?}: negative band 0");
        }
        // Three components, each within its 2 s (and one check of the clock per 64 photons).
        assert!(seconds < 3.0 * 2.0 + 5.0, "{what}: {seconds:.1} s for a 2 s budget per component");
    }
}
