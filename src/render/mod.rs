//! The render stage (section 6): Fourier volume rendering of lit clouds.
//!
//! - [`cloud`]: a lit cloud as the renderers see it (σt, SH light, phase);
//! - [`camera`]: the orthographic camera, framing, orbit and fly-through;
//! - [`spectrum`]: 3D spectra of a volume and their central slices — the
//!   projection–slice theorem that turns a parallel projection into one
//!   slice and one inverse 2D FFT;
//! - [`fourier`]: the Fourier renderer — spectra once, then per frame one
//!   SH-weighted slice and two inverse 2D FFTs, clouds composited in depth;
//! - [`pieces`]: a cloud cut into connected clouds and slabs, which the
//!   Fourier renderer composites along each pixel's ray;
//! - [`reference`]: a ray-marched renderer of the same model with exact
//!   transmittance, the brute force the Fourier renderer is measured by;
//! - [`picture`]: frames out as tone-mapped PNG or linear EXR;
//! - [`ssim`]: structural similarity of two frames as they are shown;
//! - [`spectra_file`]: spectra saved and loaded (`.cuspec`);
//!
//! `cumulus render` is `cli/render.rs`; the render stage of `cumulus run` is
//! [`preview`].

pub mod camera;
pub mod cloud;
pub mod fourier;
pub mod picture;
pub mod pieces;
pub mod preview;
pub mod ray_march;
pub mod spectra_file;
pub mod spectrum;
pub mod ssim;
