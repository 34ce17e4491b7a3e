//! The Eddington two-stream approximation of a homogeneous slab (Meador &
//! Weaver 1980, "Two-stream approximations to radiative transfer in
//! planetary atmospheres", J. Atmos. Sci. 37, table 1, eq 14 and 24): the
//! reflectance of a plane-parallel slab over a black surface, for diffuse
//! light and for a beam. The fast mode uses it for the light the cloud
//! behind a voxel sends back ([`super::fast`]; docs/conventions.md, "Fast
//! lighting's back-scatter").

/// A slab's scattering in the Eddington coefficients γ1, γ2 (and γ3 per
/// beam), from the albedo α and asymmetry g of its medium.
pub struct TwoStream {
    albedo: f64,
    g: f64,
    g1: f64,
    g2: f64,
    /// k = √(γ1² − γ2²), computed as √(2(1 − α)(γ1 + γ2)) without cancellation.
    k: f64,
}

impl TwoStream {
    pub fn new(albedo: f32, g: f32) -> TwoStream {
        let (a, g) = (albedo as f64, g as f64);
        let g1 = (7.0 - a * (4.0 + 3.0 * g)) / 4.0;
        let g2 = -(1.0 - a * (4.0 - 3.0 * g)) / 4.0;
        let k = (2.0 * (1.0 - a) * (g1 + g2)).max(0.0).sqrt();
        TwoStream { albedo: a, g, g1, g2, k }
    }

    /// Reflectance for diffuse light: γ2·tanh(kτ)/(k + γ1·tanh(kτ)).
    pub fn diffuse_reflectance(&self, tau: f32) -> f64 {
        // An opaque voxel's τ is infinite: 1e12 is as good as semi-infinite.
        let tau = (tau as f64).min(1e12);
        if !(tau > 0.0) {
            return 0.0;
        }
        // k/tanh(kτ) → 1/τ as k → 0.
        let k_over_t = if self.k * tau < 1e-7 { 1.0 / tau } else { self.k / (self.k * tau).tanh() };
        (self.g2 / (k_over_t + self.g1)).clamp(0.0, 1.0)
    }

    /// Reflectance for a beam at cosine `mu0` to the slab's normal.
    pub fn beam_reflectance(&self, tau: f32, mu0: f32) -> f64 {
        let (tau, k, g1, g2) = ((tau as f64).min(1e12), self.k, self.g1, self.g2);
        // kμ0 = 1 is a removable singularity.
        let mut mu = (mu0 as f64).max(1e-3);
        if (1.0 - k * k * mu * mu).abs() < 1e-6 {
            mu *= 1.0 + 1e-5;
        }
        if !(tau > 0.0) {
            return 0.0;
        }
        let g3 = (2.0 - 3.0 * self.g * mu) / 4.0;
        let r = if k * tau < 1e-7 {
            (g1 * tau + (g3 - g1 * mu) * (1.0 - (-tau / mu).exp())) / (1.0 + g1 * tau)
        } else {
            // Eq 14 divided through by e^{kτ}, which overflows in thick slabs.
            let a2 = g1 * g3 + g2 * (1.0 - g3);
            let e2 = (-2.0 * k * tau).exp();
            let num = (1.0 - k * mu) * (a2 + k * g3)
                - (1.0 + k * mu) * (a2 - k * g3) * e2
                - 2.0 * k * (g3 - a2 * mu) * (-tau / mu - k * tau).exp();
            self.albedo * num / ((1.0 - k * k * mu * mu) * ((k + g1) + (k - g1) * e2))
        };
        r.clamp(0.0, 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol * b.abs().max(1e-12)
    }

    #[test]
    fn thin_slabs_reflect_their_single_scattering() {
        // To first order in τ only single scattering counts: the share γ3
        // of a beam's, γ2 of diffuse light's, scattered back.
        let (tau, albedo, g, mu0) = (1e-4f32, 0.9, 0.6, 0.7);
        let slab = TwoStream::new(albedo, g);
        let g3 = (2.0 - 3.0 * g as f64 * mu0 as f64) / 4.0;
        assert!(close(slab.beam_reflectance(tau, mu0), albedo as f64 * g3 * tau as f64 / mu0 as f64, 1e-3));
        assert!(close(slab.diffuse_reflectance(tau), slab.g2 * tau as f64, 1e-3));
    }

    #[test]
    fn conservative_slabs_match_the_closed_form_and_reflect_everything_when_thick() {
        // At albedo 1 the general formula's k → 0 limit is eq 24; just
        // below 1 the general branch must agree with it.
        let (g, mu0) = (0.59f32, 0.87f32);
        let one = TwoStream::new(1.0, g);
        let near = TwoStream::new(1.0 - 1e-6, g);
        for tau in [0.1f32, 1.0, 10.0, 100.0] {
            let (gg, m) = (g as f64, mu0 as f64);
            let g1 = 0.75 * (1.0 - gg);
            let g3 = (2.0 - 3.0 * gg * m) / 4.0;
            let t = tau as f64;
            let exact = (g1 * t + (g3 - g1 * m) * (1.0 - (-t / m).exp())) / (1.0 + g1 * t);
            assert!(close(one.beam_reflectance(tau, mu0), exact, 1e-9), "tau {tau}");
            assert!(close(near.beam_reflectance(tau, mu0), exact, 1e-3), "tau {tau}");
            assert!(close(one.diffuse_reflectance(tau), g1 * t / (1.0 + g1 * t), 1e-9));
        }
        assert!(one.beam_reflectance(1e6, mu0) > 0.9999);
        assert!(one.diffuse_reflectance(1e6) > 0.9999);
    }

    #[test]
    fn absorbing_slabs_tend_to_the_semi_infinite_reflectance() {
        // R∞ = γ2/(k + γ1) for diffuse light (tanh → 1); a beam's R∞ is
        // below 1 and independent of τ once τ ≫ 1/k.
        let slab = TwoStream::new(0.9, 0.6);
        let r_inf = slab.g2 / (slab.k + slab.g1);
        assert!(close(slab.diffuse_reflectance(1e4), r_inf, 1e-9));
        let (a, b) = (slab.beam_reflectance(200.0, 0.5), slab.beam_reflectance(400.0, 0.5));
        assert!(close(a, b, 1e-9) && a > 0.0 && a < 1.0);
    }

    #[test]
    fn reflectance_grows_with_depth_and_stays_in_0_1() {
        for (albedo, g) in [(0.5f32, 0.0f32), (0.9, 0.85), (0.99999, 0.59), (1.0, -0.5)] {
            let slab = TwoStream::new(albedo, g);
            for mu0 in [0.2f32, 0.5, 1.0] {
                let mut last = 0.0;
                for tau in [0.0f32, 0.01, 0.1, 1.0, 10.0, 100.0, 1e4, f32::INFINITY] {
                    let r = slab.beam_reflectance(tau, mu0);
                    assert!((0.0..=1.0).contains(&r) && r + 1e-12 >= last, "{albedo} {g} {mu0} {tau}: {r}");
                    last = r;
                }
            }
        }
        // A beam at kμ0 = 1 (the formula's removable singularity) stays finite.
        let slab = TwoStream::new(0.3, 0.0);
        let r = slab.beam_reflectance(2.0, (1.0 / slab.k) as f32);
        assert!(r.is_finite() && r > 0.0);
    }
}
