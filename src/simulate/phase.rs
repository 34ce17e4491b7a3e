//! Phase transition with latent heat: vapour above saturation condenses into
//! cloud water, cloud water in unsaturated air evaporates, and the latent
//! heat `Q` per g/kg goes into the potential temperature.
//!
//! A plain relaxation `Δ = α·(w_v − w_max)` overshoots where condensing warms
//! the air enough to raise `w_max` past `w_v` (needs α·(1 + Q·dw_max/dT) ≤ 1).
//! Instead each cell solves for the exchange Δ* that makes it exactly
//! saturated (three Newton steps on `w_v − Δ = w_max(T + Q·Δ)`: each one
//! overshoots the root a little, as the curve is convex, by ~2% after one
//! step, ~0.04% after two, under 1e-5 after three) and
//! moves the fraction α of the way: every α in 0..=1 is overshoot-free,
//! whatever the temperature. Δ is clamped so no quantity goes negative.

use rayon::prelude::*;

use super::atmosphere::Saturation;
use super::state::Fields;

#[allow(clippy::too_many_arguments)]
pub fn phase_transition(
    vapor: &mut [f32],
    water: &mut [f32],
    theta: &mut [f32],
    dims: [usize; 3],
    dry_offset: &[f32],
    sat: Saturation,
    rate: f32,
    latent: f32,
) {
    let slab = dims[0] * dims[1];
    vapor
        .par_chunks_mut(slab)
        .zip(water.par_chunks_mut(slab))
        .zip(theta.par_chunks_mut(slab))
        .enumerate()
        .for_each(|(z, ((wv, wl), th))| {
            for n in 0..slab {
                let t = th[n] - dry_offset[z];
                // Clear, unsaturated air (most of the sky) has nothing to do:
                // Δ would clamp to zero.
                if wl[n] == 0.0 && wv[n] <= sat.w_max(t) {
                    continue;
                }
                let mut d = 0.0;
                for _ in 0..3 {
                    let tn = t + latent * d;
                    d += (wv[n] - d - sat.w_max(tn)) / (1.0 + latent * sat.slope(tn));
                }
                let delta = (rate * d).clamp(-wl[n], wv[n]);
                wv[n] -= delta;
                wl[n] += delta;
                th[n] += latent * delta;
            }
        });
}

/// The `phase_transition` effect's step (registered in [`super::effects`]).
pub fn step(f: &mut Fields) {
    let (st, s, p) = (&mut *f.state, f.settings, f.profile);
    phase_transition(
        &mut st.vapor,
        &mut st.water,
        &mut st.theta,
        f.dims,
        &p.dry_offset,
        p.saturation,
        s.effect.phase_transition.phase_rate as f32,
        s.effect.phase_transition.latent_heat as f32,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one_cell(wv: f32, wl: f32, theta: f32, rate: f32) -> (f32, f32, f32) {
        let (mut a, mut b, mut c) = ([wv], [wl], [theta]);
        phase_transition(&mut a, &mut b, &mut c, [1, 1, 1], &[0.0], Saturation::default(), rate, 2.5);
        (a[0], b[0], c[0])
    }

    #[test]
    fn conserves_water_and_balances_latent_heat() {
        let sat = Saturation::default();
        for (wv, wl, th) in [(20.0, 0.0, 15.0), (5.0, 3.0, 20.0), (12.0, 0.5, 10.0), (0.0, 2.0, 25.0)] {
            let (v, l, t) = one_cell(wv, wl, th, 0.7);
            assert!((v + l - (wv + wl)).abs() < 1e-5, "total water kept");
            assert!(((t - th) - 2.5 * (l - wl)).abs() < 1e-4, "energy: ΔE = Q·Δw_l");
            assert!(v >= 0.0 && l >= 0.0);
            // Never past saturation: a supersaturated cell ends at or above w_max.
            if wv > sat.w_max(th) {
                assert!(v >= sat.w_max(t) - 1e-3, "{v} vs {}", sat.w_max(t));
            }
        }
    }

    #[test]
    fn at_saturation_nothing_changes() {
        let th = 12.0;
        let wv = Saturation::default().w_max(th);
        let (v, l, t) = one_cell(wv, 1.0, th, 1.0);
        assert!((v - wv).abs() <= 1e-6 * wv && l == 1.0 && (t - th).abs() < 1e-5);
    }

    #[test]
    fn full_rate_reaches_saturation_without_overshoot_even_when_hot() {
        let sat = Saturation::default();
        for th in [0.0, 20.0, 40.0] {
            let wv = 1.5 * sat.w_max(th);
            let (mut v, mut l, mut t) = (wv, 0.0, th);
            for _ in 0..20 {
                (v, l, t) = one_cell(v, l, t, 1.0);
                assert!(v >= sat.w_max(t) * (1.0 - 2e-5), "overshoot at θ={th}: {}", v / sat.w_max(t) - 1.0);
            }
            assert!((v - sat.w_max(t)).abs() < 1e-3 * v, "converged to saturation");
            let _ = l;
        }
    }

    #[test]
    fn zero_vapour_and_dry_air_stay_put() {
        assert_eq!(one_cell(0.0, 0.0, 10.0, 1.0), (0.0, 0.0, 10.0));
    }
}
