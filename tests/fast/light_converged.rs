//! The converged mode's accelerated solve (diffusion-synthetic plus
//! Anderson acceleration) near albedo 1: few sweeps, an honest error
//! estimate, plain iteration's fixed point, and the same bits on any
//! thread count.

use cumulus::light::converged::{self, Convergence, Method};
use cumulus::light::model::{Component, Environment, Medium};
use cumulus::light::{accuracy, fast, sh, Effects, Lit};
use glam::Vec3;

const BANDS: usize = 3;
const K: usize = BANDS * BANDS;

/// The sun's light on a 16³ sphere of optical diameter 20 (g = 0.6).
fn solve(albedo: f32, method: Method, tolerance: f64, max: usize) -> (Lit, Convergence) {
    let grid = accuracy::sphere(16, 20.0);
    let medium = Medium { sigma_t: grid.data(), dims: grid.dims(), voxel_size: 1.0, albedo, g: 0.6 };
    let env = Environment { sun: Vec3::new(0.3, 0.2, 0.93).normalize(), ground_albedo: Some(0.3) };
    let effects = Effects::all();
    let dirs = sh::Quadrature::fibonacci(64);
    let start = fast::light(
        fast::Kernel::Sparse,
        fast::Backward::Background,
        &medium,
        &env,
        &[Component::Sun],
        &effects,
        BANDS,
        &dirs,
    )
    .pop()
    .unwrap();
    converged::light_with(
        method,
        &medium,
        &env,
        Component::Sun,
        &effects,
        BANDS,
        &dirs,
        start,
        tolerance,
        max,
    )
}

/// Relative L2 difference of the k = 0 coefficients.
fn difference(a: &Lit, b: &Lit) -> f64 {
    let (mut num, mut den) = (0.0f64, 0.0f64);
    for (x, y) in a.diffuse.iter().step_by(K).zip(b.diffuse.iter().step_by(K)) {
        num += ((*x - *y) as f64).powi(2);
        den += (*y as f64).powi(2);
    }
    (num / den).sqrt()
}

#[test]
fn near_albedo_one_the_accelerated_solve_takes_at_most_30_sweeps_and_its_estimate_holds() {
    for albedo in [0.999, 1.0] {
        let (loose, c) = solve(albedo, Method::Accelerated, 1e-3, 30);
        let (tight, t) = solve(albedo, Method::Accelerated, 1e-7, 200);
        let error = difference(&loose, &tight);
        println!("albedo {albedo}: {c:?}\ntight {t:?}\nactual error {error:.2e}");
        assert!(c.converged && c.iterations <= 30, "albedo {albedo}: {c:?}");
        assert!(t.converged, "albedo {albedo}: {t:?}");
        // Within the estimate itself (not a multiple of it).
        assert!(
            error <= c.estimated_error,
            "albedo {albedo}: actual {error:.3e} vs estimated {:.3e}",
            c.estimated_error
        );
        // The result is the last sweep's: its mean radiance is non-negative.
        assert!(loose.diffuse.iter().step_by(K).all(|v| *v >= 0.0));
    }
}

#[test]
fn the_accelerated_solve_finds_plain_iterations_fixed_point_in_far_fewer_sweeps() {
    let (fast_lit, c) = solve(0.999, Method::Accelerated, 1e-7, 200);
    let (plain_lit, p) = solve(0.999, Method::Plain, 1e-6, 5000);
    let (_, p3) = solve(0.999, Method::Plain, 1e-3, 5000);
    let gap = difference(&fast_lit, &plain_lit);
    println!("accelerated {c:?}\nplain {p:?}\nplain to 1e-3 {p3:?}\ndifference {gap:.2e}");
    assert!(c.converged && p.converged);
    assert!(gap < 1e-5, "{gap}");
    let (_, a3) = solve(0.999, Method::Accelerated, 1e-3, 200);
    assert!(
        2 * a3.iterations < p3.iterations,
        "accelerated {} vs plain {} sweeps",
        a3.iterations,
        p3.iterations
    );
}

#[test]
fn the_accelerated_solve_gives_the_same_bits_on_one_and_two_threads() {
    let run = |threads| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| solve(0.999, Method::Accelerated, 1e-3, 30))
    };
    let ((a, ca), (b, cb)) = (run(1), run(2));
    assert_eq!(ca.iterations, cb.iterations);
    assert!(a.diffuse.iter().zip(&b.diffuse).all(|(x, y)| x.to_bits() == y.to_bits()));
}
