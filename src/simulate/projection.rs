//! Pressure projection (effect `pressure_projection`): each step solves
//! ∇²p = ∇·v* and sets v = v* − ∇p, so the velocity leaves the step
//! divergence-free (Boussinesq). docs/conventions.md, Pressure projection
//! states the stencil, the boundaries and the tolerance; in short:
//!
//! - ∇· and ∇ are central differences on the collocated lattice (cell size
//!   1, velocity in cells per step) and ∇² is their product, the wide
//!   Laplacian `Σ_axes (p(+2) − 2p + p(−2))/4`. ∇·(v* − ∇p) is then exactly
//!   the Poisson residual: the divergence the solver drives below the
//!   tolerance is the one measured with central differences.
//! - Past an end, p and v take ghost values: at walls p is mirrored about
//!   the wall cell (∂p/∂n = 0) and the normal velocity is odd (zero in the
//!   wall cell), so there the central difference is the one-sided one; a
//!   periodic axis wraps; at an open face p is odd about the face cell
//!   (p = 0 there) and the face cells' divergence is not constrained — air
//!   passes through them.
//! - The wide Laplacian couples only cells two apart: the lattice falls into
//!   up to 8 independent sub-lattices (every other cell per axis, or a
//!   periodic ring), each a 7-point Poisson problem ([`super::poisson`])
//!   whose ends the boundaries decide. Each is warm-started from the last
//!   step's pressure and solved until max |∇·v| ≤ tolerance × its value
//!   before the projection.
//!
//! Every pass writes each cell from its inputs alone, slabs in parallel:
//! results are bit-identical for any number of threads.

use rayon::prelude::*;
use serde::Serialize;

use super::poisson::{End, Ends, Solver, Workspace};
use super::state::{zero_normal_velocity, Edge, Fields};
use crate::scene::Boundaries;

/// One decoupled line of an axis: every other cell, or a periodic ring.
struct Line {
    cells: Vec<usize>,
    ends: Ends,
}

/// The lines the wide stencil splits an axis into.
fn lines(e: Edge) -> Vec<Line> {
    let n = e.n;
    if n == 1 {
        // Nothing varies along the axis.
        return vec![Line { cells: vec![0], ends: Ends::Both(End::Closed, End::Closed) }];
    }
    match e.kind {
        // p mirrored about the wall cell: the line through it sees its own
        // neighbour mirrored (half a cell there), the other line itself.
        Boundaries::Walls => (0..2)
            .map(|s| {
                let cells: Vec<usize> = (s..n).step_by(2).collect();
                let lo = if cells[0] == 0 { End::Mirror } else { End::Closed };
                let hi = if *cells.last().unwrap() == n - 1 { End::Mirror } else { End::Closed };
                Line { cells, ends: Ends::Both(lo, hi) }
            })
            .collect(),
        // An odd number of cells makes one ring of every other cell.
        Boundaries::Periodic if n % 2 == 1 => {
            vec![Line { cells: (0..n).step_by(2).chain((1..n).step_by(2)).collect(), ends: Ends::Periodic }]
        }
        Boundaries::Periodic => {
            (0..2).map(|s| Line { cells: (s..n).step_by(2).collect(), ends: Ends::Periodic }).collect()
        }
        // p = 0 in the face cells, odd about them: the line through a face
        // cell ends next to a fixed 0, the other line sees minus itself.
        Boundaries::Open => (0..2)
            .filter_map(|s| {
                let all: Vec<usize> = (s..n).step_by(2).collect();
                let face = |c: usize| if c == 0 || c == n - 1 { End::Zero } else { End::Antisymmetric };
                let ends = Ends::Both(face(all[0]), face(*all.last().unwrap()));
                let cells: Vec<usize> = all.into_iter().filter(|&c| c != 0 && c != n - 1).collect();
                (!cells.is_empty()).then_some(Line { cells, ends })
            })
            .collect(),
    }
}

/// Central differences along one axis with its ghost values: cell i's is
/// `½·(s_after·u[after] − s_before·u[before])`.
struct Taps {
    before: Vec<(usize, f32)>,
    after: Vec<(usize, f32)>,
}

impl Taps {
    /// For the divergence of the axis's velocity component.
    fn divergence(e: Edge) -> Taps {
        Taps::new(e, |kind, inside| match kind {
            // The normal velocity is odd about the wall cell.
            Boundaries::Walls => (inside, -1.0),
            // Not constrained; its normal gradient is zero.
            _ => (usize::MAX, 1.0),
        })
    }

    /// For the gradient of the pressure.
    fn gradient(e: Edge) -> Taps {
        Taps::new(e, |kind, inside| match kind {
            Boundaries::Walls => (inside, 1.0),
            _ => (inside, -1.0),
        })
    }

    /// `ghost(kind, the cell inside next to the end)` gives the index and
    /// sign standing in past a non-periodic end (`usize::MAX`: the end
    /// cell itself).
    fn new(e: Edge, ghost: impl Fn(Boundaries, usize) -> (usize, f32)) -> Taps {
        let n = e.n;
        let past = |end: usize, inside: usize| -> (usize, f32) {
            if n == 1 {
                (0, 1.0)
            } else if e.wraps() {
                (n - 1 - end, 1.0)
            } else {
                match ghost(e.kind, inside) {
                    (usize::MAX, s) => (end, s),
                    g => g,
                }
            }
        };
        Taps {
            before: (0..n).map(|i| if i > 0 { (i - 1, 1.0) } else { past(0, 1.min(n - 1)) }).collect(),
            after: (0..n)
                .map(|i| if i + 1 < n { (i + 1, 1.0) } else { past(n - 1, n.saturating_sub(2)) })
                .collect(),
        }
    }

    #[inline(always)]
    fn apply(&self, i: usize, value: impl Fn(usize) -> f32) -> f32 {
        let (b, sb) = self.before[i];
        let (a, sa) = self.after[i];
        0.5 * (sa * value(a) - sb * value(b))
    }
}

/// One sub-lattice: its cells along each axis and its solver.
struct Problem {
    cells: [Vec<usize>; 3],
    solver: Solver,
}

/// How one step's projection went.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct StepStats {
    /// Conjugate-gradient iterations (one multigrid V-cycle each) of the
    /// sub-lattice that took most.
    pub iterations: usize,
    /// The solver's relative residual: max |∇·v| it leaves ÷ max |∇·v*|.
    pub residual: f32,
    /// max |∇·v| before and after the projection (per step, lattice
    /// units), measured over the cells it constrains (all but open faces).
    pub divergence_before: f32,
    pub divergence: f32,
}

impl StepStats {
    fn worst(self, other: StepStats) -> StepStats {
        StepStats {
            iterations: self.iterations.max(other.iterations),
            residual: self.residual.max(other.residual),
            divergence_before: self.divergence_before.max(other.divergence_before),
            divergence: self.divergence.max(other.divergence),
        }
    }
}

/// The projection's part of the simulation report.
#[derive(Clone, Debug, Serialize)]
pub struct Report {
    pub boundaries: &'static str,
    pub tolerance: f64,
    pub max_iterations: usize,
    pub steps: u64,
    pub last: StepStats,
    /// The largest of each figure over the steps.
    pub worst: StepStats,
}

/// The projection of one lattice: its sub-lattices' solvers, the last
/// pressure (the next step's warm start) and work space. Empty until the
/// effect first runs.
#[derive(Default)]
pub struct Projection {
    edges: Option<[Edge; 3]>,
    problems: Vec<Problem>,
    div_taps: Vec<Taps>,
    grad_taps: Vec<Taps>,
    /// p per cell (0 on open faces).
    pressure: Vec<f32>,
    f: Vec<f32>,
    p: Vec<f32>,
    ws: Workspace,
    steps: u64,
    last: StepStats,
    worst: StepStats,
}

impl Projection {
    /// The projection of a lattice with these axes (nothing allocated yet).
    pub fn new(edges: [Edge; 3]) -> Projection {
        let axes = edges.map(lines);
        let mut problems = Vec::new();
        for z in &axes[2] {
            for y in &axes[1] {
                for x in &axes[0] {
                    let cells = [x.cells.clone(), y.cells.clone(), z.cells.clone()];
                    let dims = [x.cells.len(), y.cells.len(), z.cells.len()];
                    problems.push(Problem { cells, solver: Solver::new(dims, [x.ends, y.ends, z.ends]) });
                }
            }
        }
        Projection {
            edges: Some(edges),
            problems,
            div_taps: edges.iter().map(|e| Taps::divergence(*e)).collect(),
            grad_taps: edges.iter().map(|e| Taps::gradient(*e)).collect(),
            ..Default::default()
        }
    }

    /// f32 values the projection allocates when it runs.
    pub fn floats(&self) -> usize {
        let cells: usize = self.edges.map_or(0, |e| e.iter().map(|e| e.n).product());
        let largest = self.problems.iter().map(|p| p.solver.cells()).max().unwrap_or(0);
        let ws = self.problems.iter().map(|p| p.solver.workspace_len()).max().unwrap_or(0);
        cells + 2 * largest + ws
    }

    /// The report, once the projection has run.
    pub fn report(&self, s: &crate::scene::SimulationSettings) -> Option<Report> {
        (self.steps > 0).then(|| Report {
            boundaries: s.boundaries.name(),
            tolerance: s.projection_tolerance,
            max_iterations: s.projection_iterations,
            steps: self.steps,
            last: self.last,
            worst: self.worst,
        })
    }

    fn dims(&self) -> [usize; 3] {
        self.edges.expect("built for a lattice").map(|e| e.n)
    }

    /// Whether cell i of axis a is one whose divergence is constrained (not
    /// on an open face).
    fn constrained(&self, a: usize, i: usize) -> bool {
        let e = self.edges.unwrap()[a];
        !(e.kind == Boundaries::Open && e.n > 1 && (i == 0 || i + 1 == e.n))
    }

    /// ∇·v into `out`; returns max |∇·v| over the constrained cells and
    /// max |v| (a component).
    fn divergence(&self, v: &[[f32; 3]], out: &mut [f32]) -> (f32, f32) {
        let [nx, ny, _] = self.dims();
        let slab = nx * ny;
        let [tx, ty, tz] = [&self.div_taps[0], &self.div_taps[1], &self.div_taps[2]];
        let per_slab: Vec<(f32, f32)> = out
            .par_chunks_mut(slab)
            .enumerate()
            .map(|(k, out)| {
                let (mut worst, mut largest) = (0.0f32, 0.0f32);
                let kz = self.constrained(2, k);
                for j in 0..ny {
                    let kyz = kz && self.constrained(1, j);
                    for i in 0..nx {
                        let at = |x: usize, y: usize, z: usize| x + nx * (y + ny * z);
                        let d = tx.apply(i, |x| v[at(x, j, k)][0])
                            + ty.apply(j, |y| v[at(i, y, k)][1])
                            + tz.apply(k, |z| v[at(i, j, z)][2]);
                        out[i + nx * j] = d;
                        if kyz && self.constrained(0, i) {
                            worst = worst.max(d.abs());
                        }
                        let c = v[at(i, j, k)];
                        largest = largest.max(c[0].abs()).max(c[1].abs()).max(c[2].abs());
                    }
                }
                (worst, largest)
            })
            .collect();
        per_slab.into_iter().fold((0.0, 0.0), |(a, b), (c, d)| (a.max(c), b.max(d)))
    }

    /// v −= ∇p.
    fn correct(&self, v: &mut [[f32; 3]]) {
        let [nx, ny, _] = self.dims();
        let slab = nx * ny;
        let p = &self.pressure;
        let [tx, ty, tz] = [&self.grad_taps[0], &self.grad_taps[1], &self.grad_taps[2]];
        v.par_chunks_mut(slab).enumerate().for_each(|(k, out)| {
            for j in 0..ny {
                for i in 0..nx {
                    let at = |x: usize, y: usize, z: usize| x + nx * (y + ny * z);
                    let c = &mut out[i + nx * j];
                    c[0] -= tx.apply(i, |x| p[at(x, j, k)]);
                    c[1] -= ty.apply(j, |y| p[at(i, y, k)]);
                    c[2] -= tz.apply(k, |z| p[at(i, j, z)]);
                }
            }
        });
    }

    /// Projects `v` (whose wall cells already hold zero normal velocity);
    /// `scratch` holds the divergence on the way.
    pub fn project(
        &mut self,
        v: &mut [[f32; 3]],
        scratch: &mut [f32],
        tolerance: f64,
        max_iterations: usize,
    ) -> StepStats {
        let dims = self.dims();
        let [nx, ny, _] = dims;
        let cells: usize = dims.iter().product();
        assert!(v.len() == cells && scratch.len() == cells);
        self.pressure.resize(cells, 0.0);
        let (before, largest) = self.divergence(v, scratch);
        let mut stats = StepStats { divergence_before: before, ..Default::default() };
        if before == 0.0 {
            // Divergence-free already: p = 0 is the solution.
            self.pressure.fill(0.0);
        } else {
            // Below f32's resolution of the velocity a residual is noise.
            let floor = 8.0 * f32::EPSILON * largest;
            let target = (tolerance as f32 * before).max(floor);
            let mut problems = std::mem::take(&mut self.problems);
            for pr in &problems {
                let [xs, ys, zs] = &pr.cells;
                let [mx, my, _] = pr.solver.dims();
                let n = pr.solver.cells();
                self.f.resize(n, 0.0);
                self.p.resize(n, 0.0);
                // Gather: f = 4·∇·v* (the sub-lattice's spacing is 2) and the warm start.
                let (div, pressure) = (&*scratch, &self.pressure);
                self.f.par_chunks_mut(mx * my).zip(self.p.par_chunks_mut(mx * my)).enumerate().for_each(
                    |(c, (f, p))| {
                        for (b, &y) in ys.iter().enumerate() {
                            for (a, &x) in xs.iter().enumerate() {
                                let from = x + nx * (y + ny * zs[c]);
                                f[a + mx * b] = 4.0 * div[from];
                                p[a + mx * b] = pressure[from];
                            }
                        }
                    },
                );
                let s = pr.solver.solve(&mut self.ws, &self.f, &mut self.p, 4.0 * target, max_iterations);
                stats.iterations = stats.iterations.max(s.iterations);
                stats.residual = stats.residual.max(s.residual / (4.0 * before));
                // Scatter p back, slab by slab of the lattice.
                let mut slot = vec![usize::MAX; dims[2]];
                for (c, &z) in zs.iter().enumerate() {
                    slot[z] = c;
                }
                let sub = &self.p;
                self.pressure.par_chunks_mut(nx * ny).enumerate().for_each(|(z, out)| {
                    if let Some(&c) = slot.get(z).filter(|c| **c != usize::MAX) {
                        for (b, &y) in ys.iter().enumerate() {
                            for (a, &x) in xs.iter().enumerate() {
                                out[x + nx * y] = sub[a + mx * (b + my * c)];
                            }
                        }
                    }
                });
            }
            std::mem::swap(&mut self.problems, &mut problems);
            self.correct(v);
        }
        stats.divergence = self.divergence(v, scratch).0;
        self.steps += 1;
        self.last = stats;
        self.worst = if self.steps == 1 { stats } else { self.worst.worst(stats) };
        stats
    }
}

/// The `pressure_projection` effect's step (registered in
/// [`super::effects`]).
pub fn step(f: &mut Fields) {
    let edges = f.edges();
    if f.projection.edges != Some(edges) {
        *f.projection = Projection::new(edges);
    }
    // The stencil takes the walls' normal velocity as zero.
    zero_normal_velocity(&mut f.state.velocity, edges);
    let s = f.settings;
    f.projection.project(
        &mut f.state.velocity,
        f.scratch_scalar,
        s.projection_tolerance,
        s.projection_iterations,
    );
}
