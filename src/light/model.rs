//! The light-transport model every lighting method solves: the fast sweep,
//! the converged iteration and the Monte Carlo reference all take a
//! [`Medium`] and an [`Environment`] and must agree on what they mean.
//!
//! **Medium.** Voxel (i, j, k) of the density grid is a cube of side h
//! centred at `origin + h·(i, j, k)` with constant extinction σt (the grid
//! value, in 1/world-unit; piecewise constant, no interpolation). Outside the
//! grid σt = 0. Scattering σs = albedo·σt with a Henyey–Greenstein phase
//! function of asymmetry g, normalised to 1 over the sphere:
//! `p(cos θ) = (1 − g²) / (4π (1 + g² − 2g cos θ)^1.5)`, where θ is the angle
//! between the light's direction of travel before and after scattering.
//!
//! **Directions.** A direction ω in "incident light" means *where the light
//! comes from* (like the sun direction, which points towards the sun): L_in(x, ω)
//! is the radiance arriving at x travelling along −ω. Light arriving from ω'
//! and scattered towards an eye that looks along d (from the eye into the
//! scene) turns by cos θ = ω'·d, so the in-scattered radiance the eye sees is
//! `S(x, d) = σs(x) ∫ p(ω'·d) L_in(x, ω') dω'`; this module's "in-scattered
//! radiance" [`Environment`]-independent part is the integral alone,
//! `J(x, d) = ∫ p(ω'·d) L_in(x, ω') dω'` (multiply by σs for S).
//!
//! **Light components.** Transport is linear in the sources, so each source
//! is solved for unit white light and recoloured afterwards:
//! - [`Component::Sun`]: a directional sun of irradiance 1 (on a surface
//!   facing it) from direction `sun`; L_in holds it as a delta
//!   `T_sun(x)·δ(ω − sun)`, where T_sun(x) = exp(−τ) of the optical depth
//!   from x to the grid's boundary towards the sun.
//! - [`Component::SkyZenith`] and [`Component::SkyHorizon`]: the sky's
//!   radiance for directions above the horizon (ω_z > 0) is
//!   `zenith·ω_z + horizon·(1 − ω_z)`; the two components are the two
//!   weights, `ω_z` and `1 − ω_z`, at unit radiance. A uniform sky has equal
//!   colours.
//! - Ground light (an effect, not a component): directions below the horizon
//!   (ω_z < 0) see a Lambertian ground of albedo ρ lit by the same component
//!   without the cloud's shadow, with uniform radiance
//!   `ρ/π · E` where E is the component's irradiance on a horizontal
//!   surface: `max(sun_z, 0)` for the sun, `2π/3` for the zenith weight and
//!   `π/3` for the horizon weight. Without the ground effect, and for
//!   components that are off, those directions are black.
//!
//! Light that leaves the grid is not scattered again; light entering it from
//! direction ω has the environment's radiance [`Environment::background`].

use glam::Vec3;

/// One unit-white light source of the model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Component {
    Sun,
    SkyZenith,
    SkyHorizon,
}

impl Component {
    pub fn name(self) -> &'static str {
        match self {
            Component::Sun => "sun",
            Component::SkyZenith => "sky_zenith",
            Component::SkyHorizon => "sky_horizon",
        }
    }
}

/// The participating medium: σt per voxel (x-fastest, `dims`, cube side
/// `voxel_size` world units), albedo and HG g.
#[derive(Clone, Copy, Debug)]
pub struct Medium<'a> {
    pub sigma_t: &'a [f32],
    pub dims: [usize; 3],
    pub voxel_size: f32,
    pub albedo: f32,
    pub g: f32,
}

impl Medium<'_> {
    pub fn at(&self, i: usize, j: usize, k: usize) -> f32 {
        self.sigma_t[i + self.dims[0] * (j + self.dims[1] * k)]
    }
}

/// What lights the medium, for one component at a time.
#[derive(Clone, Copy, Debug)]
pub struct Environment {
    /// Unit vector towards the sun.
    pub sun: Vec3,
    /// Ground albedo when the ground effect is on.
    pub ground_albedo: Option<f32>,
}

impl Environment {
    /// Radiance arriving from direction ω (unit) from outside the grid, for
    /// `component` (the sun's delta is not included: it is handled as
    /// transmittance, see the module doc).
    pub fn background(&self, component: Component, w: Vec3) -> f32 {
        if w.z > 0.0 {
            match component {
                Component::Sun => 0.0,
                Component::SkyZenith => w.z,
                Component::SkyHorizon => 1.0 - w.z,
            }
        } else {
            match self.ground_albedo {
                None => 0.0,
                Some(rho) => rho * std::f32::consts::FRAC_1_PI * self.horizontal_irradiance(component),
            }
        }
    }

    /// The component's irradiance on a horizontal surface (no cloud).
    pub fn horizontal_irradiance(&self, component: Component) -> f32 {
        use std::f32::consts::PI;
        match component {
            Component::Sun => self.sun.z.max(0.0),
            Component::SkyZenith => 2.0 * PI / 3.0,
            Component::SkyHorizon => PI / 3.0,
        }
    }
}

/// Henyey–Greenstein phase function, normalised over the sphere.
pub fn henyey_greenstein(g: f32, cos_theta: f32) -> f32 {
    let d = 1.0 + g * g - 2.0 * g * cos_theta;
    (1.0 - g * g) / (4.0 * std::f32::consts::PI * d * d.sqrt())
}
