//! rustfft's f32 plans for cumulus, made here and handed out as trait
//! objects.
//!
//! rustfft is generic over the float type, so whichever crate calls its
//! planner compiles every algorithm the planner may choose. Behind this
//! crate that happens once, instead of in each of cumulus's compilations
//! (its library and its unit tests; docs/benchmarks.md, "The test suite's
//! build"). A plan's `process` is then a call through `dyn Fft<f32>`.

use std::sync::Arc;

pub use rustfft::num_complex::Complex32;
pub use rustfft::Fft;

/// A planner of f32 FFTs; it keeps the plans it made, so asking twice for
/// one length gives the same plan.
pub struct Planner(rustfft::FftPlanner<f32>);

impl Planner {
    pub fn new() -> Planner {
        Planner(rustfft::FftPlanner::new())
    }

    pub fn forward(&mut self, len: usize) -> Arc<dyn Fft<f32>> {
        self.0.plan_fft_forward(len)
    }

    pub fn inverse(&mut self, len: usize) -> Arc<dyn Fft<f32>> {
        self.0.plan_fft_inverse(len)
    }
}

impl Default for Planner {
    fn default() -> Planner {
        Planner::new()
    }
}
