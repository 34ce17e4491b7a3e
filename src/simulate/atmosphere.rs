//! The ambient atmosphere: temperature, potential temperature and humidity
//! per height, and the saturation curve.
//!
//! The lattice's energy variable E is the potential temperature θ (°C at
//! ground pressure): it is what a parcel keeps when it rises without
//! condensing. Its actual temperature is `T = θ − Γ_d·z`, with Γ_d the dry
//! adiabatic lapse rate. Rising air therefore cools, its saturation
//! `w_max(T)` falls, and it condenses at the height where `w_max(T) = w_v`:
//! the same height for all air from the same ground, the flat cloud base.
//!
//! The wind profile (`[atmosphere] wind`, [`wind_at`]) is the ambient
//! horizontal velocity per layer that the `wind` effect relaxes towards.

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
    /// Ambient horizontal wind (x, y) in cells per step; empty without a
    /// wind profile ([`Profile::with_wind`]).
    pub wind: Vec<[f32; 2]>,
    pub saturation: Saturation,
    /// The layers whose centres lie below `sources.boundary_layer` (set by
    /// the simulation; `boundary_layer_mixing` mixes within them).
    pub boundary_layers: usize,
}

impl Profile {
    /// `heights`: world z of each layer's cell centres.
    pub fn new(atm: &Atmosphere, heights: impl Iterator<Item = f64>) -> Profile {
        let sat = Saturation::default();
        let heights: Vec<f64> = heights.collect();
        let (z0, z1) = (heights[0], *heights.last().expect("at least one layer"));
        let mut p = Profile {
            dry_offset: vec![],
            theta: vec![],
            vapor: vec![],
            wind: vec![],
            saturation: sat,
            boundary_layers: 0,
        };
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

impl Profile {
    /// The profile with `wind` (`[atmosphere] wind` rows) at each layer's
    /// height `origin_z + voxel_size·k`, in cells per step: world units per
    /// second × `step_seconds` / `voxel_size` (docs/conventions.md, Axes and
    /// units). No rows: no wind.
    pub fn with_wind(
        mut self,
        wind: &[[f64; 3]],
        origin_z: f64,
        voxel_size: f64,
        step_seconds: f64,
    ) -> Profile {
        let k = step_seconds / voxel_size;
        self.wind = if wind.is_empty() {
            Vec::new()
        } else {
            (0..self.theta.len())
                .map(|n| wind_at(wind, origin_z + voxel_size * n as f64).map(|c| (c * k) as f32))
                .collect()
        };
        self
    }
}

/// The horizontal wind (x, y components, world units per second) at world
/// height `z` of a profile of `[height, speed, direction]` rows with rising
/// heights (docs/conventions.md, Wind): the direction is where the wind
/// blows from, in degrees clockwise from +y (north), so the wind blows
/// towards (−sin d, −cos d). The components are interpolated linearly
/// between rows and held below the first row and above the last.
pub fn wind_at(rows: &[[f64; 3]], z: f64) -> [f64; 2] {
    let vector = |[_, speed, direction]: [f64; 3]| {
        let d = direction.to_radians();
        [-speed * d.sin(), -speed * d.cos()]
    };
    let Some(first) = rows.first() else { return [0.0; 2] };
    let above = rows.partition_point(|r| r[0] <= z);
    if above == 0 {
        return vector(*first);
    }
    if above == rows.len() {
        return vector(rows[rows.len() - 1]);
    }
    let (lo, hi) = (rows[above - 1], rows[above]);
    let f = (z - lo[0]) / (hi[0] - lo[0]);
    let (a, b) = (vector(lo), vector(hi));
    [a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_wind_is_interpolated_by_components_and_held_beyond_its_rows() {
        // 10 from the west (towards +x) at 0 m, 20 from the south (towards +y) at 1000 m.
        let rows = [[0.0, 10.0, 270.0], [1000.0, 20.0, 180.0]];
        let close = |a: [f64; 2], b: [f64; 2]| (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9;
        assert!(close(wind_at(&rows, -50.0), [10.0, 0.0]));
        assert!(close(wind_at(&rows, 0.0), [10.0, 0.0]));
        assert!(close(wind_at(&rows, 250.0), [7.5, 5.0]));
        assert!(close(wind_at(&rows, 500.0), [5.0, 10.0]));
        assert!(close(wind_at(&rows, 1000.0), [0.0, 20.0]));
        assert!(close(wind_at(&rows, 5000.0), [0.0, 20.0]));
        // From the north (0°) blows towards −y; from the east (90°) towards −x.
        assert!(close(wind_at(&[[0.0, 3.0, 0.0]], 7.0), [0.0, -3.0]));
        assert!(close(wind_at(&[[0.0, 3.0, 90.0]], 7.0), [-3.0, 0.0]));
        assert_eq!(wind_at(&[], 10.0), [0.0; 2]);
    }

    #[test]
    fn the_profile_holds_the_wind_in_cells_per_step() {
        let rows = [[0.0, 10.0, 270.0], [1000.0, 20.0, 270.0]];
        let p = Profile::new(&Atmosphere::default(), (0..5).map(|k| 25.0 + 50.0 * k as f64));
        assert!(p.wind.is_empty(), "no wind unless asked for");
        let p = p.with_wind(&rows, 25.0, 50.0, 5.0);
        assert_eq!(p.wind.len(), 5);
        for (k, w) in p.wind.iter().enumerate() {
            let m_s = 10.0 + 10.0 * (25.0 + 50.0 * k as f64) / 1000.0;
            assert!((w[0] as f64 - m_s * 5.0 / 50.0).abs() < 1e-6 && w[1].abs() < 1e-6, "{k}: {w:?}");
        }
    }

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
