//! The light stage (section 5): per-voxel incident light as spherical
//! harmonics.
//!
//! - [`model`]: the light-transport model every method solves;
//! - [`sh`]: the SH toolkit (basis, projection, HG lobes, windows, δ-M);
//! - [`reference`]: a Monte Carlo path tracer of the same model, the
//!   brute-force reference for tests and the accuracy report.

pub mod model;
pub mod reference;
pub mod sh;
