//! The ambient atmosphere: temperature, potential temperature and humidity
//! per height, and the saturation curve.
//!
//! The lattice's energy variable E is the potential temperature θ (°C at
//! ground pressure): it is what a parcel keeps when it rises without
//! condensing. Its actual temperature is `T = θ − Γ_d·z`, with Γ_d the dry
//! adiabatic lapse rate. Rising air therefore cools, its saturation
//! `w_max(T)` falls, and it condenses at the height where `w_max(T) = w_v`:
//! the same height for all air from the same ground, the flat cloud base.

use crate::scene::Atmosphere;

/// Saturation mixing ratio `w_max(T) = A·exp(−B/(T + C))` in g/kg, T in °C
/// (the Tetens / Magnus form at ground pressure: 3.8 g/kg·exp(17.27 T/(T + 237.3))).
#[derive(Clone, Copy, Debug)]
pub struct Saturation {
    pub a: f32,
    pub b: f32,
    pub c: f32,
}

impl Default for Saturation {
    fn default() -> Self {
        Saturation { a: 3.8 * 17.27f32.exp(), b: 17.27 * 237.3, c: 237.3 }
    }
}

impl Saturation {
    #[inline]
    pub fn w_max(&self, t: f32) -> f32 {
        self.a * (-self.b / (t + self.c)).exp()
    }
    /// dw_max/dT.
    #[inline]
    pub fn slope(&self, t: f32) -> f32 {
        let d = t + self.c;
        self.w_max(t) * self.b / (d * d)
    }
}

/// Ambient values for each z layer of a lattice.
#[derive(Clone, Debug)]
pub struct Profile {
    /// Γ_d·z: T = θ − dry_offset.
    pub dry_offset: Vec<f32>,
    /// Ambient potential temperature.
    pub theta: Vec<f32>,
    /// Ambient vapour, g/kg.
    pub vapor: Vec<f32>,
    pub saturation: Saturation,
}

impl Profile {
    /// `heights`: world z of each layer's cell centres.
    pub fn new(atm: &Atmosphere, heights: impl Iterator<Item = f64>) -> Profile {
        let sat = Saturation::default();
        let heights: Vec<f64> = heights.collect();
        let (z0, z1) = (heights[0], *heights.last().expect("at least one layer"));
        let mut p = Profile { dry_offset: vec![], theta: vec![], vapor: vec![], saturation: sat };
        for &z in &heights {
            let (t, dry) = atm.ambient(z);
            let f = if z1 > z0 { (z - z0) / (z1 - z0) } else { 0.0 };
            let rh = atm.ground_humidity + (atm.top_humidity - atm.ground_humidity) * f;
            p.dry_offset.push(dry as f32);
            p.theta.push((t + dry) as f32);
            p.vapor.push(rh as f32 * sat.w_max(t as f32));
        }
        p
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn saturation_matches_tetens() {
        let s = Saturation::default();
        for t in [-20.0f32, 0.0, 15.0, 30.0] {
            let tetens = 3.8 * (17.27 * t / (t + 237.3)).exp();
            assert!((s.w_max(t) - tetens).abs() <= 1e-4 * tetens, "{t}: {} vs {tetens}", s.w_max(t));
            let h = 1e-2;
            let numeric = (s.w_max(t + h) - s.w_max(t - h)) / (2.0 * h);
            assert!((s.slope(t) - numeric).abs() <= 1e-2 * numeric);
        }
    }

    #[test]
    fn rising_ambient_air_cools_and_the_air_aloft_is_stable() {
        let p = Profile::new(&Atmosphere::default(), (0..40).map(|k| 50.0 * k as f64));
        for k in 1..40 {
            assert!(p.theta[k] > p.theta[k - 1], "θ rises with height: the atmosphere is stable");
            assert!(p.theta[k] - p.dry_offset[k] < p.theta[k - 1] - p.dry_offset[k - 1] + 0.5);
            assert!(p.vapor[k] < p.vapor[k - 1]);
        }
    }
}
