//! The render stage (section 6): Fourier volume rendering of lit clouds.
//!
//! - [`spectrum`]: 3D spectra of a volume and their central slices — the
//!   projection–slice theorem that turns a parallel projection into one
//!   slice and one inverse 2D FFT.
//!
//! (Being built: the SH-weighted in-scattered image, the depth cues, the
//! ray-marched reference and the `render` command come next.)

pub mod spectrum;
