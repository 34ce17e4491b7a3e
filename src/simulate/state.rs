//! The lattice's state, and the fields an effect's step works on.
//!
//! Every effect reads and writes only through [`Fields`]: the state, one
//! scratch field per type, the effect's own work space, and the inputs that do not change during a run.

use rayon::prelude::*;

use super::atmosphere::Profile;
use crate::scene::Boundaries;

/// The lattice's state.
#[derive(Clone, Debug, PartialEq)]
pub struct State {
    pub velocity: Vec<[f32; 3]>,
    pub vapor: Vec<f32>,
    pub water: Vec<f32>,
    pub theta: Vec<f32>,
}

impl State {
    /// At rest in the ambient atmosphere.
    pub(super) fn ambient(dims: [usize; 3], profile: &Profile) -> State {
        let slab = dims[0] * dims[1];
        let n = slab * dims[2];
        let layer = |f: &[f32]| (0..n).map(|i| f[i / slab]).collect::<Vec<f32>>();
        State {
            velocity: vec![[0.0; 3]; n],
            vapor: layer(&profile.vapor),
            water: vec![0.0; n],
            theta: layer(&profile.theta),
        }
    }

    /// Total vapour + cloud water (g/kg summed over cells), summed per slab
    /// and then over slabs in order, so it does not depend on threads.
    pub fn total_water(&self, dims: [usize; 3]) -> f64 {
        let slab = dims[0] * dims[1];
        let per_slab: Vec<f64> = self
            .vapor
            .par_chunks(slab)
            .zip(self.water.par_chunks(slab))
            .map(|(v, w)| v.iter().zip(w).map(|(a, b)| *a as f64 + *b as f64).sum())
            .collect();
        per_slab.iter().sum()
    }

    /// Semi-Lagrangian advection does not conserve mass where the flow
    /// converges or diverges; scaling vapour and cloud water by one factor
    /// restores the total (keeping them non-negative).
    pub(super) fn restore_water(&mut self, total: f64, dims: [usize; 3]) {
        let now = self.total_water(dims);
        if now > 0.0 && total > 0.0 {
            let f = (total / now) as f32;
            self.vapor.par_iter_mut().chain(self.water.par_iter_mut()).for_each(|w| *w *= f);
        }
    }

    /// The first cell that is not finite or has negative water, if any.
    pub(super) fn first_bad(&self) -> Option<(usize, &'static str)> {
        let why = |n: usize| -> Option<&'static str> {
            if !self.velocity[n].iter().all(|c| c.is_finite()) {
                Some("velocity is not finite")
            } else if !self.theta[n].is_finite() {
                Some("temperature is not finite")
            } else if !(self.vapor[n] >= 0.0 && self.vapor[n].is_finite()) {
                Some("vapour is negative or not finite")
            } else if !(self.water[n] >= 0.0 && self.water[n].is_finite()) {
                Some("cloud water is negative or not finite")
            } else {
                None
            }
        };
        // A branch-free pass over chunks finds a bad chunk; only that one is
        // searched cell by cell.
        const CHUNK: usize = 4096;
        let ok = |n: usize| {
            let v = self.velocity[n];
            (v[0].is_finite() & v[1].is_finite() & v[2].is_finite() & self.theta[n].is_finite())
                & (self.vapor[n] >= 0.0 && self.vapor[n] < f32::INFINITY)
                & (self.water[n] >= 0.0 && self.water[n] < f32::INFINITY)
        };
        let chunks = self.vapor.len().div_ceil(CHUNK);
        let bad_chunk = (0..chunks).into_par_iter().find_first(|&c| {
            let end = ((c + 1) * CHUNK).min(self.vapor.len());
            !(c * CHUNK..end).fold(true, |all, n| all & ok(n))
        })?;
        let end = ((bad_chunk + 1) * CHUNK).min(self.vapor.len());
        (bad_chunk * CHUNK..end).find_map(|n| why(n).map(|w| (n, w)))
    }
}

/// An effect's own work space, kept between steps in the effect's slot
/// (e.g. the pressure projection's last pressure, MacCormack's scratch):
/// the effect makes it at its first step ([`workspace`]), the plan counts
/// it through the effect's `bytes_per_cell` (`simulate/effects.rs`).
pub type Workspace = Box<dyn std::any::Any + Send>;

/// The running effect's work space of type `T`, made by `make` at its first
/// step (or when the one there is of another type).
pub fn workspace<T: Send + 'static>(slot: &mut Option<Workspace>, make: impl FnOnce() -> T) -> &mut T {
    if !slot.as_ref().is_some_and(|w| w.is::<T>()) {
        *slot = Some(Box::new(make()));
    }
    slot.as_mut().and_then(|w| w.downcast_mut()).expect("made above")
}

/// What one step of one effect works on. Each operator writes a new field
/// from the old one into the scratch field of its type, then swaps the two:
/// 16 B/cell of scratch beside the state's 24.
pub struct Fields<'a> {
    pub state: &'a mut State,
    pub scratch_velocity: &'a mut Vec<[f32; 3]>,
    pub scratch_scalar: &'a mut Vec<f32>,
    pub dims: [usize; 3],
    /// The ambient atmosphere (buoyancy and phase transition measure against it).
    pub profile: &'a Profile,
    /// The scene's coefficients.
    pub settings: &'a crate::scene::SimulationSettings,
    /// The running effect's own work space ([`workspace`]).
    pub workspace: &'a mut Option<Workspace>,
}

impl Fields<'_> {
    /// The lattice's axes with the scene's side faces.
    pub fn edges(&self) -> [Edge; 3] {
        Edge::of(self.dims, self.settings.boundaries)
    }
}

/// One axis of the lattice and what lies past its ends (docs/conventions.md,
/// Boundaries): walls and open faces repeat the end cell (zero flux, zero
/// normal gradient), a periodic axis wraps round. The ground and the top
/// (z) are always walls.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Edge {
    pub n: usize,
    pub kind: Boundaries,
}

impl Edge {
    /// The axes of a lattice whose side faces are `sides`.
    pub fn of(dims: [usize; 3], sides: Boundaries) -> [Edge; 3] {
        [
            Edge { n: dims[0], kind: sides },
            Edge { n: dims[1], kind: sides },
            Edge { n: dims[2], kind: Boundaries::Walls },
        ]
    }

    /// Walls on every face.
    pub fn walls(dims: [usize; 3]) -> [Edge; 3] {
        Edge::of(dims, Boundaries::Walls)
    }

    pub fn wraps(self) -> bool {
        self.kind == Boundaries::Periodic
    }

    /// The cell `d` (−1, 0 or 1) away from cell `i`: past an end the end
    /// cell itself, or the opposite end on a periodic axis.
    #[inline(always)]
    pub fn step(self, i: usize, d: isize) -> usize {
        let j = i as isize + d;
        if j >= 0 && (j as usize) < self.n {
            j as usize
        } else if self.wraps() {
            j.rem_euclid(self.n as isize) as usize
        } else {
            i
        }
    }

    /// A coordinate (cells) on a periodic axis as the lower corner of its
    /// linear lookup and the upper corner's weight; the upper corner is the
    /// next cell, the first after the last. A non-finite coordinate lands
    /// on the first cell.
    #[inline(always)]
    pub fn wrapped(self, p: f32) -> (usize, f32) {
        let n = self.n as f32;
        // A back-trace rarely leaves by more than one lap: there the lap is
        // added or taken off directly, which is what rem_euclid's fmod
        // gives too (exactly: p − n is exact for n ≤ p < 2n, and fmod of
        // −n < p < 0 is p itself, to which rem_euclid adds n), at a
        // fraction of a library call's cost.
        let q = if (0.0..n).contains(&p) {
            p
        } else if p < 0.0 && p > -n {
            p + n
        } else if p >= n && p < 2.0 * n {
            p - n
        } else {
            p.rem_euclid(n)
        };
        // rem_euclid of a tiny negative p rounds to n itself: that is 0.
        if !(q >= 0.0 && q < n) {
            return (0, 0.0);
        }
        let lo = (q as usize).min(self.n - 1);
        (lo, q - lo as f32)
    }
}

/// No flow through a wall: the normal velocity is zero on each face whose
/// axis has walls (the ground and the top always; the sides unless they
/// are periodic or open).
pub fn zero_normal_velocity(v: &mut [[f32; 3]], edges: [Edge; 3]) {
    let [nx, ny, nz] = edges.map(|e| e.n);
    let walls = edges.map(|e| e.kind == Boundaries::Walls);
    let slab = nx * ny;
    v.par_chunks_mut(slab).enumerate().for_each(|(z, s)| {
        if walls[0] {
            for y in 0..ny {
                s[nx * y][0] = 0.0;
                s[nx * y + nx - 1][0] = 0.0;
            }
        }
        if walls[1] {
            for x in 0..nx {
                s[x][1] = 0.0;
                s[x + nx * (ny - 1)][1] = 0.0;
            }
        }
        if walls[2] && (z == 0 || z == nz - 1) {
            s.iter_mut().for_each(|c| c[2] = 0.0);
        }
    });
}
