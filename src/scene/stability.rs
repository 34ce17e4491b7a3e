//! The stability bound of the velocity operator (eq 2, `simulate/velocity.rs`),
//! by von Neumann analysis: [`max_amplification`] is the largest |eigenvalue|
//! of the 3×3 amplification matrix of one step over all wave numbers, and
//! must not exceed 1 (docs/conventions.md, Stability of the lattice).
//!
//! Pure formulas of the coefficients, here so that the scene's validation
//! and the simulation use the same ones without the scene importing the
//! simulation. The symbol mirrors the stencil of `simulate/velocity.rs`: a
//! change to one is a change to the other.

/// Largest |eigenvalue| of the amplification matrix of one step, over a
/// 33³ grid of wave numbers in [−π, π]³ (including 0 and ±π).
pub fn max_amplification(kv: f64, kp: f64) -> f64 {
    use std::f64::consts::PI;
    const N: usize = 33;
    let t = |i: usize| -PI + 2.0 * PI * i as f64 / (N - 1) as f64;
    let mut worst = 0.0f64;
    for i in 0..N {
        for j in 0..N {
            for k in 0..N {
                let th = [t(i), t(j), t(k)];
                let lap = th.iter().map(|a| 2.0 * a.cos() - 2.0).sum::<f64>() / 6.0;
                let s = th.map(f64::sin);
                let mut m = [[0.0; 3]; 3];
                for a in 0..3 {
                    for b in 0..3 {
                        let g = if a == b { 2.0 * th[a].cos() - 2.0 } else { -s[a] * s[b] };
                        m[a][b] = kp * g + if a == b { 1.0 + kv * lap } else { 0.0 };
                    }
                }
                for e in symmetric_eigenvalues(m) {
                    worst = worst.max(e.abs());
                }
            }
        }
    }
    worst
}

/// The largest pressure coefficient that is stable with viscosity `kv`
/// (0 when none is).
pub fn max_stable_pressure(kv: f64) -> f64 {
    if max_amplification(kv, 0.0) > 1.0 + 1e-9 {
        return 0.0;
    }
    let (mut lo, mut hi) = (0.0, 2.0);
    for _ in 0..30 {
        let mid = 0.5 * (lo + hi);
        if max_amplification(kv, mid) <= 1.0 + 1e-9 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    lo
}

/// Eigenvalues of a real symmetric 3×3 matrix (trigonometric method).
fn symmetric_eigenvalues(m: [[f64; 3]; 3]) -> [f64; 3] {
    let p1 = m[0][1] * m[0][1] + m[0][2] * m[0][2] + m[1][2] * m[1][2];
    if p1 < 1e-300 {
        return [m[0][0], m[1][1], m[2][2]];
    }
    let q = (m[0][0] + m[1][1] + m[2][2]) / 3.0;
    let p2 = (m[0][0] - q).powi(2) + (m[1][1] - q).powi(2) + (m[2][2] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    let b = |r: usize, c: usize| (m[r][c] - if r == c { q } else { 0.0 }) / p;
    let det = b(0, 0) * (b(1, 1) * b(2, 2) - b(1, 2) * b(2, 1))
        - b(0, 1) * (b(1, 0) * b(2, 2) - b(1, 2) * b(2, 0))
        + b(0, 2) * (b(1, 0) * b(2, 1) - b(1, 1) * b(2, 0));
    let phi = (det / 2.0).clamp(-1.0, 1.0).acos() / 3.0;
    let e1 = q + 2.0 * p * phi.cos();
    let e3 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    [e1, 3.0 * q - e1 - e3, e3]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn eigenvalues_match_a_known_matrix() {
        let mut e = symmetric_eigenvalues([[2.0, 1.0, 0.0], [1.0, 2.0, 0.0], [0.0, 0.0, 5.0]]);
        e.sort_by(f64::total_cmp);
        for (a, b) in e.iter().zip([1.0, 3.0, 5.0]) {
            assert!((a - b).abs() < 1e-12, "{e:?}");
        }
    }

    #[test]
    fn stability_bound_is_where_a_mode_starts_to_grow() {
        // Pure viscosity: stable exactly up to k_v = 1.
        assert!(max_amplification(1.0, 0.0) <= 1.0 + 1e-12);
        assert!(max_amplification(1.01, 0.0) > 1.0);
        for kv in [0.0, 0.2, 0.5] {
            let kp = max_stable_pressure(kv);
            assert!(kp > 0.0);
            assert!(max_amplification(kv, kp) <= 1.0 + 1e-9);
            assert!(max_amplification(kv, kp * 1.02) > 1.0 + 1e-6);
        }
    }
}
