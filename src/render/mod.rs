//! The render stage (section 6): Fourier volume rendering of lit clouds.
//!
//! - [`cloud`]: a lit cloud as the renderers see it (σt, SH light, phase);
//! - [`camera`]: the orthographic camera, framing, orbit and fly-through;
//! - [`spectrum`]: 3D spectra of a volume and their central slices — the
//!   projection–slice theorem that turns a parallel projection into one
//!   slice and one inverse 2D FFT.

pub mod camera;
pub mod cloud;
pub mod picture;
pub mod spectrum;
