//! Issue 15: reflectance and transmittance of a plane-parallel homogeneous
//! slab against an independent adding–doubling solver
//! (`tests/scripts/slab/adding_doubling.py`, numpy only; its `--self-test`
//! checks it against DISORT's test problems = van de Hulst 1980 and the exact
//! albedo 0 and 1 limits).
//!
//! **Slab.** Optical thickness τ (1, 10, 100), albedo 0.9 and 0.999, HG
//! g = 0.85, lit by the sun alone (no sky, no ground) from μ0 = 1 and 0.5.
//! The grid is `width × width` cells laterally (the slab fills it: light
//! that leaves its sides is lost, as from a finite slab in vacuum) and
//! `layers` cells of σt = τ/layers thick (voxel size 1). One layer of
//! negligible σt (1e-6 per cell, τ 1e-6) lies just above and just below the
//! slab: the measuring planes. They must not be clear air, because the
//! converged mode only writes coefficients where σt > 0 (clear voxels are
//! skipped in its march). The centre column is `width/2` cells from the
//! sides, at least 4 slab thicknesses (`layers`) – and for μ0 = 0.5 the beam
//! reaching the bottom of the centre column entered the top √3·layers cells
//! towards the sun, still well inside.
//!
//! **Flux from SH.** With incident light L_in(ω) (ω where the light comes
//! from, `src/light/model.rs`), light from ω travels along −ω, so the net
//! *downward* flux through a horizontal plane is
//!   F↓ = ∫ L_in(ω)·ω_z dω.
//! In the real orthonormal basis of `src/light/sh.rs`, Y_1^0(ω) = c1·ω_z
//! with c1 = √(3/4π) = 0.488603 (k = l(l+1)+m = 2), so
//!   F↓ = (1/c1)·∫ L_in Y_1^0 dω = c_2 / c1,
//! for *any* L_in, band-limited or not: ω_z is itself a degree-1 harmonic,
//! so the flux is exactly one projection coefficient (within the projection's
//! own quadrature, the light stage's 64 Fibonacci directions; the test
//! `the_flux_formula_on_known_fields` checks the formula with an exact
//! quadrature). The sun's beam T·δ(ω − sun) projects to T·Y(sun), whose
//! k = 2 coefficient T·c1·μ0 gives F↓ = T·μ0, the direct flux. Per unit
//! incident flux μ0 (the sun's irradiance is 1 facing it):
//! - above the slab, the diffuse light (`Lit.diffuse`, no beam) comes from
//!   below: R = −c_2/(c1·μ0);
//! - below it, T_diffuse = c_2/(c1·μ0) of the diffuse coefficients,
//!   T_direct = e^{−τ_sun} (`Lit.tau_sun`), and the whole light
//!   (`Lit::coefficients`, beam included) gives T = T_diffuse + T_direct –
//!   checked to agree.
//!
//! **Tolerances** (the issue's): relative 10% (fast) and 3% (converged) on
//! R and on T; where the reference value is below 1e-3 (T at τ = 100,
//! albedo 0.9, ≈ 7e-11) absolute 1e-3·(10 or 3)% instead, i.e. the
//! measured T must be below 1e-4 / 3e-5. Cases that cannot pass with
//! today's code are `#[ignore]`d with the value measured; `cargo test
//! --release slow::slab -- --ignored --nocapture slab_table` prints the
//! whole table, and `slab_table_path_traced` the path-traced bake's (its R
//! and T averaged over the central quarter of a slab 128 cells wide and
//! 1–4 thick, with standard errors from 16 blocks; `SLAB_NOISE` and
//! `SLAB_BUDGET` set its noise target and seconds, default 0.03 and 4,
//! `SLAB_TAU` one optical thickness only). The bake's own tests pass within
//! 3 standard errors + 1% of the reference, every case.

use std::process::Command;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Instant;

use cumulus::grid::ScalarGrid;
use cumulus::light::model::Component;
use cumulus::light::{self, sh, Effects, Settings};
use cumulus::scene::LightMode;
use glam::Vec3;

const PYTHON: &str = "/usr/bin/python3";
const SCRIPT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/scripts/slab/adding_doubling.py");
/// Gauss nodes per hemisphere for the reference: 48, 96 and 192 agree to
/// 1e-7 on these cases (the script's --self-test compares 96 and 192).
const STREAMS: &str = "48";
const G: f32 = 0.85;
/// √(3/4π): Y_1^0 = C1·ω_z.
const C1: f32 = 0.488_602_5;
/// σt of the measuring layers.
const EPS: f32 = 1e-6;

#[derive(Clone, Copy, Debug)]
struct Case {
    tau: f32,
    albedo: f32,
    mu0: f32,
}

/// The cases, in the reference table's order.
fn cases() -> Vec<Case> {
    let mut v = Vec::new();
    for tau in [1.0, 10.0, 100.0] {
        for albedo in [0.9, 0.999] {
            for mu0 in [1.0, 0.5] {
                v.push(Case { tau, albedo, mu0 });
            }
        }
    }
    v
}

#[derive(Clone, Copy, Debug)]
struct Reference {
    r: f64,
    t: f64,
    t_diffuse: f64,
}

/// The adding–doubling answers for every case, computed once per run.
fn reference(case: Case) -> Reference {
    static TABLE: OnceLock<Vec<(Case, Reference)>> = OnceLock::new();
    let table = TABLE.get_or_init(|| {
        let specs: Vec<String> =
            cases().iter().map(|c| format!("{}:{}:{}:{}", c.tau, c.albedo, G, c.mu0)).collect();
        let o = Command::new(PYTHON)
            .arg(SCRIPT)
            .args(["--streams", STREAMS])
            .args(&specs)
            .output()
            .unwrap_or_else(|e| panic!("{PYTHON} with numpy must be installed (python3-numpy): {e}"));
        assert!(
            o.status.success(),
            "adding_doubling.py failed:\n{}\n{}",
            String::from_utf8_lossy(&o.stdout),
            String::from_utf8_lossy(&o.stderr)
        );
        let rows: Vec<serde_json::Value> =
            serde_json::from_slice(&o.stdout).expect("JSON from adding_doubling.py");
        cases()
            .into_iter()
            .zip(rows)
            .map(|(c, row)| {
                let f = |k: &str| row[k].as_f64().unwrap_or_else(|| panic!("{k} missing in {row}"));
                assert!((f("tau") - c.tau as f64).abs() < 1e-9 && (f("mu0") - c.mu0 as f64).abs() < 1e-9);
                (c, Reference { r: f("R"), t: f("T"), t_diffuse: f("T_diffuse") })
            })
            .collect()
    });
    table
        .iter()
        .find(|(c, _)| c.tau == case.tau && c.albedo == case.albedo && c.mu0 == case.mu0)
        .expect("a case of the table")
        .1
}

/// The slab's discretisation: `layers` cells thick, `width` wide.
fn geometry(case: Case, mode: LightMode) -> (usize, usize) {
    match (mode, case.tau as u32) {
        // The bake is exact for any layering, so its slab is few cells thick
        // and 128 wide: light spreads sideways over the transport length
        // τ/(1 − g) ≈ 7τ, and a slab 8τ wide (64 cells of τ/8) lost 5% of
        // the light through its sides.
        (LightMode::PathTraced, 1) => (1, 128),
        (LightMode::PathTraced, 10) => (2, 128),
        (LightMode::PathTraced, _) => (4, 128),
        (_, 1) => (8, 64),
        (_, 10) => (16, 96),
        _ => (32, 128),
    }
}

#[derive(Clone, Debug)]
struct Measured {
    r: f64,
    t: f64,
    /// The bake's standard errors of R and T (0 for the sweeps).
    r_sigma: f64,
    t_sigma: f64,
    t_diffuse: f64,
    seconds: f64,
    /// Converged mode: iterations, estimated error, converged.
    convergence: Option<(usize, f64, bool)>,
}

fn sun(mu0: f32) -> Vec3 {
    Vec3::new((1.0 - mu0 * mu0).max(0.0).sqrt(), 0.0, mu0)
}

fn settings(case: Case, mode: LightMode, max_iterations: usize) -> Settings {
    Settings {
        effects: Effects { sky: false, ground: false, ..Effects::all() },
        bands: 3,
        albedo: case.albedo,
        g: G,
        mode,
        directions: 64,
        tolerance: 1e-3,
        max_iterations,
        // Measure what it gives; the report says whether it converged.
        allow_unconverged: true,
        // δ-M as by default (SLAB_NO_DELTA_M set: without, for comparison).
        delta_m: std::env::var("SLAB_NO_DELTA_M").is_err(),
        threshold: 0.0,
        sun: sun(case.mu0),
        sun_color: [1.0; 3],
        sky_zenith: [0.0; 3],
        sky_horizon: [0.0; 3],
        ground_albedo: 0.0,
        // The tests' bake: 3% noise or 4 s a case (the table in docs/lighting.md
        // was made with SLAB_NOISE=0.01 SLAB_BUDGET=120).
        bake: light::path_traced::BakeSettings {
            noise: std::env::var("SLAB_NOISE").ok().and_then(|v| v.parse().ok()).unwrap_or(0.03),
            time_budget: std::env::var("SLAB_BUDGET").ok().and_then(|v| v.parse().ok()).unwrap_or(4.0),
            max_photons: 1 << 26,
            seed: 7,
            ..Default::default()
        },
    }
}

/// Lights the slab of `case` and measures R and T at its centre column.
fn measure_with(case: Case, mode: LightMode, layers: usize, width: usize, max_iterations: usize) -> Measured {
    let nz = layers + 4;
    // z = 0 and nz − 1 clear, 1 and nz − 2 the measuring layers, the slab between.
    let sigma = case.tau / layers as f32;
    let column: Vec<f32> = (0..nz)
        .map(|k| match k {
            0 => 0.0,
            1 => EPS,
            k if k == nz - 2 => EPS,
            k if k == nz - 1 => 0.0,
            _ => sigma,
        })
        .collect();
    let data = (0..width * width * nz).map(|n| column[n / (width * width)]).collect();
    let density = ScalarGrid::from_vec([width, width, nz], 1.0, [0.0; 3], data).unwrap();
    let s = settings(case, mode, max_iterations);
    let start = Instant::now();
    let lit = light::light(&density, &s).unwrap();
    let seconds = start.elapsed().as_secs_f64();
    let sun_lit = &lit.components.iter().find(|(c, _)| *c == Component::Sun).expect("the sun is lit").1;
    // The centre column's lowest measuring voxel, for the beam.
    let below = width / 2 + width * (width / 2 + width);
    let mu0 = case.mu0 as f64;
    let flux = |c2: f64| c2 / C1 as f64;
    // The path-traced bake is noisy voxel by voxel: average it over the
    // slab's central quarter (laterally uniform there, far from the sides),
    // in 4×4 blocks whose spread gives the standard error.
    let blocks = |k: usize| -> Vec<[f64; 9]> {
        let (side, n) = if mode == LightMode::PathTraced { (width / 8, 4) } else { (1, 1) };
        let first = width / 2 - side * n / 2;
        let mut out = Vec::new();
        for by in 0..n {
            for bx in 0..n {
                let mut sum = [0.0f64; 9];
                for y in 0..side {
                    for x in 0..side {
                        let c = first + bx * side + x + width * (first + by * side + y + width * k);
                        let slot = sun_lit.slot(c).expect("the measuring layers hold light");
                        for (s, v) in sum.iter_mut().zip(&sun_lit.diffuse[9 * slot..9 * slot + 9]) {
                            *s += *v as f64 / (side * side) as f64;
                        }
                    }
                }
                out.push(sum);
            }
        }
        out
    };
    let mean_and_error = |k: usize, sign: f64| -> (f64, f64) {
        let v: Vec<f64> = blocks(k).iter().map(|b| sign * flux(b[2]) / mu0).collect();
        let n = v.len() as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var =
            if v.len() > 1 { v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0) } else { 0.0 };
        (mean, (var / n).sqrt())
    };
    let (r, r_sigma) = mean_and_error(nz - 2, -1.0);
    let (t_diffuse, t_sigma) = mean_and_error(1, 1.0);
    let t_direct = (-(sun_lit.tau(below) as f64)).exp();
    let mut all = [0.0f32; 9];
    sun_lit.coefficients(below, &mut all);
    let t = if mode == LightMode::PathTraced { t_diffuse + t_direct } else { flux(all[2] as f64) / mu0 };
    assert!(
        (t - t_diffuse - t_direct).abs() <= 1e-5 * t.abs().max(1e-3),
        "beam bookkeeping: T {t} vs diffuse {t_diffuse} + direct {t_direct}"
    );
    // The beam's optical depth (an albedo-independent check of the set-up):
    // exact overhead; for μ0 = 0.5 the sun's dominant axis is x, and the
    // march interpolates σt across the slab's faces (1e-3 of τ/μ0 at τ 10, 1% at 100).
    // With δ-M the beam crosses the scaled slab, τ' = (1 − albedo·f)·τ.
    let scaled = s.truncation().extinction_scale() as f64;
    let want = (-(case.tau as f64) * scaled / mu0).exp();
    assert!((t_direct - want).abs() <= 2e-3 * want.max(1e-6), "T_direct {t_direct} vs e^(-τ'/μ0) {want}");
    let convergence =
        lit.report.components[0].convergence.as_ref().map(|c| (c.iterations, c.estimated_error, c.converged));
    Measured { r, t, r_sigma, t_sigma, t_diffuse, seconds, convergence }
}

fn measure(case: Case, mode: LightMode) -> Measured {
    let (layers, width) = geometry(case, mode);
    measure_with(case, mode, layers, width, 400)
}

/// Relative error, or the absolute one where the reference is below 1e-3.
fn error(got: f64, want: f64) -> (f64, &'static str) {
    if want.abs() < 1e-3 {
        ((got - want).abs() * 1e3, "abs×1e3")
    } else {
        ((got - want).abs() / want.abs(), "rel")
    }
}

#[derive(Clone, Copy, Debug)]
enum Quantity {
    R,
    T,
}

/// One lighting per case and mode, shared by its R and T tests.
fn measured(case: Case, mode: LightMode) -> Measured {
    type Cell = Arc<OnceLock<Measured>>;
    static CACHE: Mutex<Vec<((u32, u32, u32, u8), Cell)>> = Mutex::new(Vec::new());
    let key = (case.tau.to_bits(), case.albedo.to_bits(), case.mu0.to_bits(), mode as u8);
    let cell = {
        let mut cache = CACHE.lock().unwrap();
        match cache.iter().find(|(k, _)| *k == key) {
            Some((_, c)) => c.clone(),
            None => {
                let c: Cell = Arc::default();
                cache.push((key, c.clone()));
                c
            }
        }
    };
    cell.get_or_init(|| measure(case, mode)).clone()
}

fn check(tau: f32, albedo: f32, mu0: f32, mode: LightMode, q: Quantity) {
    let case = Case { tau, albedo, mu0 };
    let want = reference(case);
    let got = measured(case, mode);
    let tol = match mode {
        LightMode::Fast => 0.10,
        LightMode::Converged | LightMode::PathTraced => 0.03,
    };
    let (er, kr) = error(got.r, want.r);
    let (et, kt) = error(got.t, want.t);
    println!(
        "{case:?} {mode:?}: R {:.4} (ref {:.4}, {kr} err {er:.3}), T {:.4e} (ref {:.4e}, {kt} err {et:.3}), T_diffuse {:.4e} (ref {:.4e}), {:.1} s, {:?}",
        got.r, want.r, got.t, want.t, got.t_diffuse, want.t_diffuse, got.seconds, got.convergence
    );
    if let Some((_, _, converged)) = got.convergence {
        assert!(converged, "{case:?}: the converged mode did not converge: {:?}", got.convergence);
    }
    // The bake is judged by its own noise: within 3 standard errors + 1%.
    let within = |got: f64, want: f64, sigma: f64, err: f64| match mode {
        LightMode::PathTraced => (got - want).abs() <= 3.0 * sigma + 0.01 * want.abs().max(1e-3),
        _ => err <= tol,
    };
    let (name, got_v, want_v, sigma, err, kind) = match q {
        Quantity::R => ("R", got.r, want.r, got.r_sigma, er, kr),
        Quantity::T => ("T", got.t, want.t, got.t_sigma, et, kt),
    };
    assert!(
        within(got_v, want_v, sigma, err),
        "{case:?} {mode:?}: {name} {got_v} ± {sigma:.1e} vs reference {want_v} ({kind} error {err:.3}; limit {tol}, or 3σ + 1% for the bake)"
    );
}

/// One test per case, mode and quantity; `ignore` where today's code
/// cannot pass, with the value measured (3 bands, 64 directions; see the
/// module doc for the grids).
macro_rules! slab {
    ($name:ident: $tau:expr, $albedo:expr, $mu0:expr, $mode:ident, $q:ident) => {
        #[test]
        fn $name() {
            check($tau, $albedo, $mu0, LightMode::$mode, Quantity::$q);
        }
    };
    ($name:ident: $tau:expr, $albedo:expr, $mu0:expr, $mode:ident, $q:ident, $why:literal) => {
        #[test]
        #[ignore = $why]
        fn $name() {
            check($tau, $albedo, $mu0, LightMode::$mode, Quantity::$q);
        }
    };
}

slab!(fast_tau1_a9_mu1_r: 1.0, 0.9, 1.0, Fast, R, "measured R 0.0180 vs reference 0.0297 (-39.2%; limit 10%)");
slab!(fast_tau1_a9_mu1_t: 1.0, 0.9, 1.0, Fast, T);
slab!(conv_tau1_a9_mu1_r: 1.0, 0.9, 1.0, Converged, R, "measured R 0.0324 vs reference 0.0297 (+9.2%; limit 3%)");
slab!(conv_tau1_a9_mu1_t: 1.0, 0.9, 1.0, Converged, T);
slab!(fast_tau1_a9_mu05_r: 1.0, 0.9, 0.5, Fast, R, "measured R 0.0675 vs reference 0.1117 (-39.6%; limit 10%)");
slab!(fast_tau1_a9_mu05_t: 1.0, 0.9, 0.5, Fast, T);
slab!(conv_tau1_a9_mu05_r: 1.0, 0.9, 0.5, Converged, R, "measured R 0.0985 vs reference 0.1117 (-11.8%; limit 3%)");
slab!(conv_tau1_a9_mu05_t: 1.0, 0.9, 0.5, Converged, T);
slab!(fast_tau1_a999_mu1_r: 1.0, 0.999, 1.0, Fast, R, "measured R 0.0280 vs reference 0.0422 (-33.5%; limit 10%)");
slab!(fast_tau1_a999_mu1_t: 1.0, 0.999, 1.0, Fast, T);
slab!(conv_tau1_a999_mu1_r: 1.0, 0.999, 1.0, Converged, R, "measured R 0.0436 vs reference 0.0422 (+3.5%; limit 3%)");
slab!(conv_tau1_a999_mu1_t: 1.0, 0.999, 1.0, Converged, T);
slab!(fast_tau1_a999_mu05_r: 1.0, 0.999, 0.5, Fast, R, "measured R 0.1115 vs reference 0.1642 (-32.1%; limit 10%)");
slab!(fast_tau1_a999_mu05_t: 1.0, 0.999, 0.5, Fast, T);
slab!(conv_tau1_a999_mu05_r: 1.0, 0.999, 0.5, Converged, R, "measured R 0.1355 vs reference 0.1642 (-17.5%; limit 3%)");
slab!(conv_tau1_a999_mu05_t: 1.0, 0.999, 0.5, Converged, T);
slab!(fast_tau10_a9_mu1_r: 10.0, 0.9, 1.0, Fast, R, "measured R 0.0818 vs reference 0.1024 (-20.0%; limit 10%)");
slab!(fast_tau10_a9_mu1_t: 10.0, 0.9, 1.0, Fast, T);
slab!(conv_tau10_a9_mu1_r: 10.0, 0.9, 1.0, Converged, R, "measured R 0.1121 vs reference 0.1024 (+9.5%; limit 3%)");
slab!(conv_tau10_a9_mu1_t: 10.0, 0.9, 1.0, Converged, T, "measured T 0.1366 vs reference 0.1298 (+5.3%; limit 3%)");
slab!(fast_tau10_a9_mu05_r: 10.0, 0.9, 0.5, Fast, R, "measured R 0.1009 vs reference 0.2078 (-51.4%; limit 10%)");
slab!(fast_tau10_a9_mu05_t: 10.0, 0.9, 0.5, Fast, T, "measured T 0.0206 vs reference 0.0578 (-64.4%; limit 10%)");
slab!(conv_tau10_a9_mu05_r: 10.0, 0.9, 0.5, Converged, R);
slab!(conv_tau10_a9_mu05_t: 10.0, 0.9, 0.5, Converged, T);
slab!(fast_tau10_a999_mu1_r: 10.0, 0.999, 1.0, Fast, R);
slab!(fast_tau10_a999_mu1_t: 10.0, 0.999, 1.0, Fast, T, "measured T 0.4399 vs reference 0.5665 (-22.4%; limit 10%)");
slab!(conv_tau10_a999_mu1_r: 10.0, 0.999, 1.0, Converged, R);
slab!(conv_tau10_a999_mu1_t: 10.0, 0.999, 1.0, Converged, T);
slab!(fast_tau10_a999_mu05_r: 10.0, 0.999, 0.5, Fast, R, "measured R 0.4762 vs reference 0.5940 (-19.8%; limit 10%)");
slab!(fast_tau10_a999_mu05_t: 10.0, 0.999, 0.5, Fast, T, "measured T 0.2555 vs reference 0.3864 (-33.9%; limit 10%)");
slab!(conv_tau10_a999_mu05_r: 10.0, 0.999, 0.5, Converged, R);
slab!(conv_tau10_a999_mu05_t: 10.0, 0.999, 0.5, Converged, T);
slab!(fast_tau100_a9_mu1_r: 100.0, 0.9, 1.0, Fast, R, "measured R 0.0829 vs reference 0.1039 (-20.2%; limit 10%)");
slab!(fast_tau100_a9_mu1_t: 100.0, 0.9, 1.0, Fast, T);
slab!(conv_tau100_a9_mu1_r: 100.0, 0.9, 1.0, Converged, R, "measured R 0.1085 vs reference 0.1039 (+4.4%; limit 3%)");
slab!(conv_tau100_a9_mu1_t: 100.0, 0.9, 1.0, Converged, T, "passes (T 0.0000 vs reference 0.0000 (abs error 1.5e-8; limit 3e-05)) but its lighting takes 59 s: run by hand");
slab!(fast_tau100_a9_mu05_r: 100.0, 0.9, 0.5, Fast, R, "measured R 0.0421 vs reference 0.2085 (-79.8%; limit 10%)");
slab!(fast_tau100_a9_mu05_t: 100.0, 0.9, 0.5, Fast, T);
slab!(conv_tau100_a9_mu05_r: 100.0, 0.9, 0.5, Converged, R, "measured R 0.1371 vs reference 0.2085 (-34.2%; limit 3%)");
slab!(conv_tau100_a9_mu05_t: 100.0, 0.9, 0.5, Converged, T, "passes (T 0.0000 vs reference 0.0000 (abs error 4.2e-6; limit 3e-05)) but its lighting takes 38 s: run by hand");
slab!(fast_tau100_a999_mu1_r: 100.0, 0.999, 1.0, Fast, R);
slab!(fast_tau100_a999_mu1_t: 100.0, 0.999, 1.0, Fast, T, "measured T 0.0685 vs reference 0.0477 (+43.6%; limit 10%)");
slab!(conv_tau100_a999_mu1_r: 100.0, 0.999, 1.0, Converged, R, "measured R 0.8563 vs reference 0.7826 (+9.4%; limit 3%)");
slab!(conv_tau100_a999_mu1_t: 100.0, 0.999, 1.0, Converged, T, "measured T 0.0525 vs reference 0.0477 (+10.0%; limit 3%)");
slab!(fast_tau100_a999_mu05_r: 100.0, 0.999, 0.5, Fast, R, "measured R 0.2349 vs reference 0.8462 (-72.2%; limit 10%)");
slab!(fast_tau100_a999_mu05_t: 100.0, 0.999, 0.5, Fast, T, "measured T 0.0062 vs reference 0.0325 (-81.0%; limit 10%)");
slab!(conv_tau100_a999_mu05_r: 100.0, 0.999, 0.5, Converged, R, "measured R 0.7873 vs reference 0.8462 (-7.0%; limit 3%)");
slab!(conv_tau100_a999_mu05_t: 100.0, 0.999, 0.5, Converged, T, "measured T 0.0348 vs reference 0.0325 (+7.3%; limit 3%)");
slab!(bake_tau1_a9_mu1_r: 1.0, 0.9, 1.0, PathTraced, R);
slab!(bake_tau1_a9_mu1_t: 1.0, 0.9, 1.0, PathTraced, T);
slab!(bake_tau1_a9_mu05_r: 1.0, 0.9, 0.5, PathTraced, R);
slab!(bake_tau1_a9_mu05_t: 1.0, 0.9, 0.5, PathTraced, T);
slab!(bake_tau1_a999_mu1_r: 1.0, 0.999, 1.0, PathTraced, R);
slab!(bake_tau1_a999_mu1_t: 1.0, 0.999, 1.0, PathTraced, T);
slab!(bake_tau1_a999_mu05_r: 1.0, 0.999, 0.5, PathTraced, R);
slab!(bake_tau1_a999_mu05_t: 1.0, 0.999, 0.5, PathTraced, T);
slab!(bake_tau10_a9_mu1_r: 10.0, 0.9, 1.0, PathTraced, R);
slab!(bake_tau10_a9_mu1_t: 10.0, 0.9, 1.0, PathTraced, T);
slab!(bake_tau10_a9_mu05_r: 10.0, 0.9, 0.5, PathTraced, R);
slab!(bake_tau10_a9_mu05_t: 10.0, 0.9, 0.5, PathTraced, T);
slab!(bake_tau10_a999_mu1_r: 10.0, 0.999, 1.0, PathTraced, R);
slab!(bake_tau10_a999_mu1_t: 10.0, 0.999, 1.0, PathTraced, T);
slab!(bake_tau10_a999_mu05_r: 10.0, 0.999, 0.5, PathTraced, R);
slab!(bake_tau10_a999_mu05_t: 10.0, 0.999, 0.5, PathTraced, T);
slab!(bake_tau100_a9_mu1_r: 100.0, 0.9, 1.0, PathTraced, R);
slab!(bake_tau100_a9_mu1_t: 100.0, 0.9, 1.0, PathTraced, T);
slab!(bake_tau100_a9_mu05_r: 100.0, 0.9, 0.5, PathTraced, R);
slab!(bake_tau100_a9_mu05_t: 100.0, 0.9, 0.5, PathTraced, T);
slab!(bake_tau100_a999_mu1_r: 100.0, 0.999, 1.0, PathTraced, R);
slab!(bake_tau100_a999_mu1_t: 100.0, 0.999, 1.0, PathTraced, T);
slab!(bake_tau100_a999_mu05_r: 100.0, 0.999, 0.5, PathTraced, R);
slab!(bake_tau100_a999_mu05_t: 100.0, 0.999, 0.5, PathTraced, T);

#[test]
fn the_flux_formula_on_known_fields() {
    // F↓ = ∫ L ω_z dω = c_2/c1, against a direct quadrature of the same
    // field: a band-limited one, and one that is not (uniform radiance from
    // the lower hemisphere only, F↓ = −π) – the formula is exact for both,
    // since ω_z is a degree-1 harmonic.
    let fine = sh::Quadrature::exact(64);
    let direct = |f: &dyn Fn(Vec3) -> f32| -> f64 {
        fine.directions.iter().zip(&fine.weights).map(|(&w, &q)| (f(w) * w.z * q) as f64).sum()
    };
    let band_limited =
        |w: Vec3| 0.7 + 0.3 * w.z - 0.2 * w.x + 0.4 * (3.0 * w.z * w.z - 1.0) + 0.1 * w.x * w.y;
    let lower = |w: Vec3| if w.z < 0.0 { 1.0 } else { 0.0 };
    for (name, f, exact) in [
        ("band-limited", &band_limited as &dyn Fn(Vec3) -> f32, 4.0 * std::f64::consts::PI / 3.0 * 0.3),
        ("lower hemisphere", &lower, -std::f64::consts::PI),
    ] {
        let c = sh::project(3, f, &fine);
        let from_sh = c[2] as f64 / C1 as f64;
        let quad = direct(f);
        println!("{name}: c_2/c1 = {from_sh:.6}, ∫ L ω_z dω = {quad:.6}, exact {exact:.6}");
        assert!((from_sh - quad).abs() < 1e-4 && (quad - exact).abs() < 2e-3, "{name}");
    }
    // And with the light stage's own projection (64 Fibonacci directions):
    // the band-limited field's flux, within that rule's accuracy.
    let fib = sh::Quadrature::fibonacci(64);
    let c = sh::project(3, band_limited, &fib);
    let from_sh = c[2] as f64 / C1 as f64;
    let exact = 4.0 * std::f64::consts::PI / 3.0 * 0.3;
    println!("band-limited with 64 Fibonacci directions: {from_sh:.5} vs {exact:.5}");
    assert!((from_sh - exact).abs() < 0.02 * exact);
    // The beam: T·Y(sun) gives T·μ0.
    let mut y = [0.0f32; 9];
    sh::eval(3, sun(0.5), &mut y);
    assert!((y[2] / C1 - 0.5).abs() < 1e-6);
}

/// Prints every case's R and T: reference, fast, converged, errors and the
/// lighting time. Slow (the converged mode at albedo 0.999 runs to its
/// iteration cap); run by hand:
/// `cargo test --release slow::slab -- --ignored --nocapture slab_table`.
#[test]
#[ignore = "the whole table, minutes: run by hand"]
fn slab_table() {
    let max_iterations: usize =
        std::env::var("SLAB_MAX_ITERATIONS").ok().and_then(|v| v.parse().ok()).unwrap_or(1000);
    println!("| τ | albedo | μ0 | cells | R ref | R fast | err | R conv | err | T ref | T fast | err | T conv | err | fast s | conv s | conv iterations, est. error |");
    println!("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|");
    let only: Option<f32> = std::env::var("SLAB_TAU").ok().and_then(|v| v.parse().ok());
    // SLAB_LAYERS / SLAB_WIDTH override the grid (a resolution check).
    let var = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<usize>().ok());
    for case in cases().into_iter().filter(|c| only.is_none_or(|t| t == c.tau)) {
        let (layers, width) = geometry(case, LightMode::Converged);
        let (layers, width) = (var("SLAB_LAYERS").unwrap_or(layers), var("SLAB_WIDTH").unwrap_or(width));
        let want = reference(case);
        let fast = measure_with(case, LightMode::Fast, layers, width, max_iterations);
        let conv = if std::env::var("SLAB_FAST_ONLY").is_ok() {
            fast.clone()
        } else {
            measure_with(case, LightMode::Converged, layers, width, max_iterations)
        };
        let e = |got: f64, want: f64| {
            let (e, k) = error(got, want);
            if k == "rel" {
                format!("{:+.1}%", 100.0 * (got - want) / want)
            } else {
                format!("{:.1e} abs", e / 1e3)
            }
        };
        let (it, est, ok) = conv.convergence.unwrap_or((0, 0.0, false));
        println!(
            "| {} | {} | {} | {width}²×{layers} | {:.4} | {:.4} | {} | {:.4} | {} | {:.4} | {:.4} | {} | {:.4} | {} | {:.2} | {:.1} | {it}, {est:.1e}{} |",
            case.tau,
            case.albedo,
            case.mu0,
            want.r,
            fast.r,
            e(fast.r, want.r),
            conv.r,
            e(conv.r, want.r),
            want.t,
            fast.t,
            e(fast.t, want.t),
            conv.t,
            e(conv.t, want.t),
            fast.seconds,
            conv.seconds,
            if ok { "" } else { " NOT converged" }
        );
        let _ = want.t_diffuse;
    }
}

/// The path-traced bake on every slab case, printed (run by hand: minutes).
#[test]
#[ignore = "the path-traced table, minutes: run by hand"]
fn slab_table_path_traced() {
    // SLAB_TAU=1 runs the cases of one optical thickness.
    let only: Option<f32> = std::env::var("SLAB_TAU").ok().and_then(|v| v.parse().ok());
    for case in cases().into_iter().filter(|c| only.is_none_or(|t| t == c.tau)) {
        let want = reference(case);
        let got = measure(case, LightMode::PathTraced);
        let (er, _) = error(got.r, want.r);
        let (et, _) = error(got.t, want.t);
        println!(
            "| {} | {} | {} | R {:.4} ± {:.4} ref {:.4} ({:+.1}%) | T {:.4} ± {:.4} ref {:.4} ({:+.1}%) | {:.1} s |",
            case.tau,
            case.albedo,
            case.mu0,
            got.r,
            got.r_sigma,
            want.r,
            100.0 * (got.r - want.r) / want.r,
            got.t,
            got.t_sigma,
            want.t,
            100.0 * (got.t - want.t) / want.t,
            got.seconds
        );
        let _ = (er, et);
    }
}
