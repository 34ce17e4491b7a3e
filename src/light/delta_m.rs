//! δ-M truncation (Wiscombe 1977): the one owner of the medium that the SH
//! methods see (docs/conventions.md, "δ-M truncation").
//!
//! A few SH bands cannot hold a cloud's forward peak: a 3-band HG lobe of
//! g = 0.8 loses half of the multiply scattered light, 5 bands gain a
//! quarter. δ-M moves the share `f = g^L` of the scattering (the part of the
//! phase function beyond the L bands kept) into the unscattered direction,
//! where it costs nothing, and solves the rest exactly:
//!
//! - σt' = (1 − α·f)·σt, α' = α·(1 − f)/(1 − α·f), g' = (g − f)/(1 − f);
//!   so σs' = α'·σt' = α·(1 − f)·σt, and the scattering that is left has
//!   the HG lobe of g' (which keeps the phase function's mean cosine g: the
//!   moved peak plus (1 − f)·g');
//! - the light stage solves the scaled medium (the sun's beam too, whose
//!   transmittance is then e^{−τ'}), and the renderers draw it (σt' for the
//!   transmittance to the eye, σs' and δ-M's own scaled lobe,
//!   [`Truncation::moments`], for the scattered light), so the Fourier
//!   preview, the ray-marched reference and the Blender baked material
//!   agree (the sweeps scatter by HG(g'), whose first two moments are the
//!   same);
//! - the sun's single scattering towards the eye stays exact: the beam is
//!   scattered by the exact HG lobe of g with σs, which per unit σs' is
//!   `p_HG(g, sun·d)/(1 − f)` ([`Truncation::beam_weight`]).
//!
//! The Monte Carlo reference traces the original medium: it is the check.
//! `f` is 0 when δ-M is off and for g ≤ 0 (no forward peak to move).

use glam::Vec3;

use super::model::henyey_greenstein;
use super::sh;

/// The scaling of one medium (albedo α, asymmetry g) for L SH bands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Truncation {
    /// The medium's own single-scattering albedo.
    pub albedo: f32,
    /// The medium's own Henyey–Greenstein asymmetry.
    pub g: f32,
    /// f: the share of the scattering moved into the forward direction.
    pub fraction: f32,
}

impl Truncation {
    /// δ-M for `bands` SH bands when `on`, otherwise none.
    pub fn new(albedo: f32, g: f32, bands: usize, on: bool) -> Truncation {
        let fraction = if on && g > 0.0 { g.powi(bands as i32) } else { 0.0 };
        Truncation { albedo, g, fraction }
    }

    /// No truncation: the medium as it is.
    pub fn none(albedo: f32, g: f32) -> Truncation {
        Truncation { albedo, g, fraction: 0.0 }
    }

    pub fn is_on(&self) -> bool {
        self.fraction > 0.0
    }

    /// σt'/σt = 1 − α·f, in (0, 1] (f ≤ |g| < 1).
    pub fn extinction_scale(&self) -> f32 {
        1.0 - self.albedo * self.fraction
    }

    /// α' = α·(1 − f)/(1 − α·f).
    pub fn albedo(&self) -> f32 {
        self.albedo * (1.0 - self.fraction) / self.extinction_scale()
    }

    /// g' = (g − f)/(1 − f).
    pub fn g(&self) -> f32 {
        (self.g - self.fraction) / (1.0 - self.fraction)
    }

    /// The weight of the sun's beam (per unit transmittance) in the light
    /// a voxel scatters towards an eye looking along `d`, per unit σs': the
    /// exact lobe `p_HG(g, sun·d)` scaled by σs/σs' = 1/(1 − f).
    pub fn beam_weight(&self, sun: Vec3, d: Vec3) -> f32 {
        henyey_greenstein(self.g, sun.dot(d)) / (1.0 - self.fraction)
    }

    /// The Legendre moments χ'_l = (g^l − f)/(1 − f), l < `bands`, by which
    /// the renderers scatter the SH light towards the eye, per unit σs':
    /// δ-M's own scaled phase function (Wiscombe 1977), which keeps the
    /// first `bands` moments of the cloud's lobe less the moved peak, so the
    /// light of every band kept is scattered as the cloud scatters it (the
    /// peak is the smaller σt' along the ray to the eye). HG(g') has the
    /// same χ'_1 = g' but larger higher moments (g'^2 = 0.40 against χ'_2 =
    /// 0.30 at g 0.9 and 3 bands), which over-weights the light's band 2.
    pub fn moments(&self, bands: usize) -> Vec<f32> {
        let (g, f) = (self.g as f64, self.fraction as f64);
        (0..bands).map(|l| ((g.powi(l as i32) - f) / (1.0 - f)) as f32).collect()
    }

    /// The zonal kernel of the whole truncated phase function, the moved
    /// peak `f·δ` plus `(1 − f)` times the scaled lobe of [`Self::moments`]
    /// (per unit σs of the cloud): J of the δ-M light at a point, to set
    /// beside J of the cloud itself. Its moments f + (g^l − f) = g^l are the
    /// cloud's own lobe's in every band kept, so it is that lobe. (The
    /// renderers leave the peak out and draw it as the smaller σt' along the
    /// ray to the eye instead.)
    pub fn phase_zonal(&self, bands: usize) -> Vec<f32> {
        sh::hg_zonal(self.g, bands)
    }

    /// Scales σt in place to σt'.
    pub fn scale_extinction(&self, sigma_t: &mut [f32]) {
        if self.is_on() {
            let s = self.extinction_scale();
            sigma_t.iter_mut().for_each(|v| *v *= s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scaled medium keeps the phase function's first two moments (1
    /// and g: the peak moved forward plus HG of g') and the absorption, and
    /// scatters σs' + f·σs = σs.
    #[test]
    fn the_first_moments_the_absorption_and_the_scattering_are_kept() {
        for (g, bands) in [(0.85f32, 2usize), (0.85, 3), (0.6, 4), (0.9, 5)] {
            let t = Truncation::new(0.9, g, bands, true);
            let f = t.fraction as f64;
            assert!((f - (g as f64).powi(bands as i32)).abs() < 1e-6);
            let mean_cosine = f + (1.0 - f) * t.g() as f64;
            assert!((mean_cosine - g as f64).abs() < 1e-6, "g {g} L {bands}: {mean_cosine}");
            let (s, a) = (t.extinction_scale() as f64, t.albedo() as f64);
            assert!((s * a + f * 0.9 - 0.9).abs() < 1e-6);
            assert!((s * (1.0 - a) - 0.1).abs() < 1e-6);
        }
    }

    /// δ-M's scaled lobe plus the moved peak is the cloud's lobe in every
    /// band kept (f + (1 − f)·χ'_l = g^l), its mean cosine is g', and without
    /// δ-M it is the cloud's lobe, g^l.
    #[test]
    fn the_scaled_lobe_keeps_every_moment_of_the_bands_kept() {
        for (g, bands) in [(0.9f32, 3usize), (0.85, 2), (0.6, 5), (0.9, 4)] {
            let t = Truncation::new(1.0, g, bands, true);
            let (f, m) = (t.fraction as f64, t.moments(bands));
            assert_eq!(m.len(), bands);
            assert!((m[0] - 1.0).abs() < 1e-6 && (m[1] - t.g()).abs() < 1e-5, "g {g} L {bands}: {m:?}");
            for (l, &m) in m.iter().enumerate() {
                let whole = f + (1.0 - f) * m as f64;
                assert!((whole - (g as f64).powi(l as i32)).abs() < 1e-5, "g {g} L {bands} l {l}: {whole}");
            }
            let off = Truncation::new(1.0, g, bands, false).moments(bands);
            assert!(off
                .iter()
                .enumerate()
                .all(|(l, &m)| (m as f64 - (g as f64).powi(l as i32)).abs() < 1e-6));
        }
        // The case the drawing was changed for: χ'_2 = 0.299, g'² = 0.399.
        let t = Truncation::new(1.0, 0.9, 3, true);
        assert!((t.moments(3)[2] - 0.299).abs() < 1e-3 && (t.g().powi(2) - 0.399).abs() < 1e-3);
    }

    /// g = 0.85 (docs/conventions.md, "δ-M truncation"): f 0.72, 0.61, 0.52 for 2, 3, 4 bands.
    #[test]
    fn fractions_for_a_cloud_droplet_lobe() {
        for (bands, want) in [(2, 0.7225f32), (3, 0.614), (4, 0.522)] {
            let f = Truncation::new(0.999, 0.85, bands, true).fraction;
            assert!((f - want).abs() < 1e-3, "{bands} bands: {f}");
        }
    }

    #[test]
    fn off_or_backward_it_is_the_medium_itself() {
        for t in [
            Truncation::new(0.9, 0.8, 3, false),
            Truncation::new(0.9, -0.5, 3, true),
            Truncation::none(0.9, 0.8),
        ] {
            assert_eq!((t.extinction_scale(), t.albedo(), t.g()), (1.0, 0.9, t.g));
            let (s, d) = (Vec3::Z, Vec3::new(0.6, 0.0, 0.8));
            assert_eq!(t.beam_weight(s, d), henyey_greenstein(t.g, s.dot(d)));
        }
    }

    #[test]
    fn albedo_one_stays_one_and_strong_peaks_stay_finite() {
        let t = Truncation::new(1.0, 0.99, 1, true);
        assert!((t.albedo() - 1.0).abs() < 1e-6);
        assert!(t.extinction_scale() > 0.0 && t.g().abs() < 1e-5);
        assert!(t.beam_weight(Vec3::Z, Vec3::Z).is_finite());
    }
}
