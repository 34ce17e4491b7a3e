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
use super::state::{workspace, zero_normal_velocity, Edge, Fields};
use crate::scene::Boundaries;

/// max |x| over `xs` (0 for none; a NaN is passed over, as by f32::max):
/// eight running maxima, which the compiler keeps in one vector register,
/// instead of one long chain of dependent ones (max ignores order, so the
/// value is the same).
fn largest_abs(xs: &[f32]) -> f32 {
    let mut m = [0.0f32; 8];
    let chunks = xs.chunks_exact(8);
    let rest = chunks.remainder();
    for c in chunks {
        for l in 0..8 {
            let x = c[l].abs();
            m[l] = if x > m[l] { x } else { m[l] };
        }
    }
    rest.iter().chain(&m).fold(0.0f32, |m, x| if x.abs() > m { x.abs() } else { m })
}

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
}

/// One sub-lattice: its cells along each axis and its solver.
struct Problem {
    cells: [Vec<usize>; 3],
    /// Per layer of the lattice, the sub-lattice's layer there (or none).
    layer_of: Vec<Option<usize>>,
    ends: [Ends; 3],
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
/// A bound on [`Projection::floats`] × 4 per lattice cell (the pressure,
/// every sub-lattice's right-hand side and solution, and the largest one's
/// solver workspace with the coarse levels; a test checks it).
pub const MAX_BYTES_PER_CELL: usize = 28;

#[derive(Default)]
pub struct Projection {
    edges: Option<[Edge; 3]>,
    /// Sub-lattices, those through one z line of the lattice together.
    problems: Vec<Problem>,
    /// How many sub-lattices share one z line.
    per_z_line: usize,
    div_taps: Vec<Taps>,
    grad_taps: Vec<Taps>,
    /// p per cell (0 on open faces).
    pressure: Vec<f32>,
    /// Per sub-lattice, its right-hand side and pressure (kept from step
    /// to step: the warm start of a solver that iterates).
    f: Vec<Vec<f32>>,
    p: Vec<Vec<f32>>,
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
                    let mut layer_of = vec![None; edges[2].n];
                    for (c, &k) in z.cells.iter().enumerate() {
                        layer_of[k] = Some(c);
                    }
                    let solver = Solver::new(dims, [x.ends, y.ends, z.ends]);
                    problems.push(Problem { cells, layer_of, ends: [x.ends, y.ends, z.ends], solver });
                }
            }
        }
        Projection {
            edges: Some(edges),
            problems,
            per_z_line: axes[0].len() * axes[1].len(),
            div_taps: edges.iter().map(|e| Taps::divergence(*e)).collect(),
            grad_taps: edges.iter().map(|e| Taps::gradient(*e)).collect(),
            ..Default::default()
        }
    }

    /// f32 values the projection allocates when it runs.
    pub fn floats(&self) -> usize {
        let cells: usize = self.edges.map_or(0, |e| e.iter().map(|e| e.n).product());
        let sub: usize = self.problems.iter().map(|p| p.solver.cells()).sum();
        let ws = self.problems.iter().map(|p| p.solver.workspace_len()).max().unwrap_or(0);
        cells + 2 * sub + ws
    }

    /// The report, once the projection has run.
    pub fn report(&self, s: &crate::scene::SimulationSettings) -> Option<Report> {
        (self.steps > 0).then(|| Report {
            boundaries: s.boundaries.name(),
            tolerance: s.effect.pressure_projection.projection_tolerance,
            max_iterations: s.effect.pressure_projection.projection_iterations,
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

    /// The cells of axis a whose divergence is constrained: all but the
    /// ends of an open axis.
    fn constrained_range(&self, a: usize) -> std::ops::Range<usize> {
        let n = self.edges.unwrap()[a].n;
        (0..n).find(|&i| self.constrained(a, i)).unwrap_or(n)
            ..(0..n).rfind(|&i| self.constrained(a, i)).map_or(0, |i| i + 1)
    }

    /// ∇·v into `out`; returns max |∇·v| over the constrained cells and
    /// max |v| (a component). Row by row: a row's y and z taps are four
    /// whole rows, and inside the row (x ± 1, signs 1) the arithmetic is
    /// the taps' without them (× 1 is exact), in loops the compiler
    /// vectorises.
    fn divergence(&self, v: &[[f32; 3]], out: &mut [f32]) -> (f32, f32) {
        let [nx, ny, _] = self.dims();
        let slab = nx * ny;
        let [tx, ty, tz] = [&self.div_taps[0], &self.div_taps[1], &self.div_taps[2]];
        let (cx, cy, cz) = (self.constrained_range(0), self.constrained_range(1), self.constrained_range(2));
        let row = |y: usize, z: usize| &v[nx * (y + ny * z)..nx * (y + ny * z) + nx];
        out.par_chunks_mut(slab)
            .enumerate()
            .map(|(k, out)| {
                let (mut worst, mut largest) = (0.0f32, 0.0f32);
                let ((zb, szb), (za, sza)) = (tz.before[k], tz.after[k]);
                for j in 0..ny {
                    let ((yb, syb), (ya, sya)) = (ty.before[j], ty.after[j]);
                    let (c, yb, ya, zb, za) = (row(j, k), row(yb, k), row(ya, k), row(j, zb), row(j, za));
                    let o = &mut out[nx * j..nx * j + nx];
                    // (x + y) + z, in this order.
                    let d = |x: f32, i: usize| {
                        x + 0.5 * (sya * ya[i][1] - syb * yb[i][1]) + 0.5 * (sza * za[i][2] - szb * zb[i][2])
                    };
                    for i in 1..nx.saturating_sub(1) {
                        o[i] = d(0.5 * (c[i + 1][0] - c[i - 1][0]), i);
                    }
                    for i in [0, nx - 1] {
                        let ((b, sb), (a, sa)) = (tx.before[i], tx.after[i]);
                        o[i] = d(0.5 * (sa * c[a][0] - sb * c[b][0]), i);
                    }
                    if cz.contains(&k) && cy.contains(&j) && !cx.is_empty() {
                        worst = worst.max(largest_abs(&o[cx.clone()]));
                    }
                    largest = largest.max(largest_abs(c.as_flattened()));
                }
                (worst, largest)
            })
            // max is exact and ignores order: the same for any threads.
            .reduce(|| (0.0, 0.0), |(a, b), (c, d)| (a.max(c), b.max(d)))
    }

    /// v −= ∇p, row by row as [`Self::divergence`].
    fn correct(&self, v: &mut [[f32; 3]]) {
        let [nx, ny, _] = self.dims();
        let slab = nx * ny;
        let p = &self.pressure;
        let [tx, ty, tz] = [&self.grad_taps[0], &self.grad_taps[1], &self.grad_taps[2]];
        let row = |y: usize, z: usize| &p[nx * (y + ny * z)..nx * (y + ny * z) + nx];
        v.par_chunks_mut(slab).enumerate().for_each(|(k, out)| {
            let ((zb, szb), (za, sza)) = (tz.before[k], tz.after[k]);
            for j in 0..ny {
                let ((yb, syb), (ya, sya)) = (ty.before[j], ty.after[j]);
                let (c, yb, ya, zb, za) = (row(j, k), row(yb, k), row(ya, k), row(j, zb), row(j, za));
                let out = &mut out[nx * j..nx * j + nx];
                let yz = |o: &mut [f32; 3], i: usize| {
                    o[1] -= 0.5 * (sya * ya[i] - syb * yb[i]);
                    o[2] -= 0.5 * (sza * za[i] - szb * zb[i]);
                };
                for i in 1..nx.saturating_sub(1) {
                    out[i][0] -= 0.5 * (c[i + 1] - c[i - 1]);
                    yz(&mut out[i], i);
                }
                // The ends (one cell if the row has one: `-=` only once).
                for i in std::iter::once(0).chain((nx > 1).then_some(nx - 1)) {
                    let ((b, sb), (a, sa)) = (tx.before[i], tx.after[i]);
                    out[i][0] -= 0.5 * (sa * c[a] - sb * c[b]);
                    yz(&mut out[i], i);
                }
            }
        });
    }

    /// Each sub-lattice's f = 4·∇·v* (its spacing is 2) from the divergence
    /// `div`, layer by layer of the lattice: the sub-lattices through one
    /// layer gathered together, so each layer is read from memory once.
    fn gather(&mut self, div: &[f32]) {
        let [nx, ny, _] = self.dims();
        let per_line = self.per_z_line;
        for (group, f) in self.problems.chunks(per_line).zip(self.f.chunks_mut(per_line)) {
            let zs = &group[0].cells[2];
            let mut layers: Vec<Vec<&mut [f32]>> =
                (0..zs.len()).map(|_| Vec::with_capacity(per_line)).collect();
            for (pr, f) in group.iter().zip(f.iter_mut()) {
                let [mx, my, _] = pr.solver.dims();
                for (l, f) in layers.iter_mut().zip(f.chunks_mut(mx * my)) {
                    l.push(f);
                }
            }
            layers.into_par_iter().zip(zs.par_iter()).for_each(|(mut outs, &z)| {
                for (pr, f) in group.iter().zip(outs.iter_mut()) {
                    let [xs, ys, _] = &pr.cells;
                    let mx = xs.len();
                    for (b, &y) in ys.iter().enumerate() {
                        let row = &div[nx * (y + ny * z)..nx * (y + ny * z + 1)];
                        for (o, &x) in f[mx * b..mx * (b + 1)].iter_mut().zip(xs) {
                            *o = 4.0 * row[x];
                        }
                    }
                }
            });
        }
    }

    /// Every sub-lattice's p back into the lattice's pressure, slab by slab.
    fn scatter(&mut self) {
        let [nx, ny, _] = self.dims();
        let per_line = self.per_z_line;
        let (problems, subs) = (&self.problems, &self.p);
        self.pressure.par_chunks_mut(nx * ny).enumerate().for_each(|(k, out)| {
            for (group, subs) in problems.chunks(per_line).zip(subs.chunks(per_line)) {
                let Some(c) = group[0].layer_of[k] else { continue };
                for (pr, sub) in group.iter().zip(subs) {
                    let [xs, ys, _] = &pr.cells;
                    let [mx, my, _] = pr.solver.dims();
                    for (b, &y) in ys.iter().enumerate() {
                        let from = &sub[mx * (b + my * c)..mx * (b + 1 + my * c)];
                        let row = &mut out[nx * y..nx * (y + 1)];
                        for (&v, &x) in from.iter().zip(xs) {
                            row[x] = v;
                        }
                    }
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
        let cells: usize = self.dims().iter().product();
        assert!(v.len() == cells && scratch.len() == cells);
        self.pressure.resize(cells, 0.0);
        let (before, largest) = self.divergence(v, scratch);
        let mut stats = StepStats { divergence_before: before, ..Default::default() };
        if self.f.len() != self.problems.len() {
            let zeros = |pr: &Problem| vec![0.0; pr.solver.cells()];
            self.f = self.problems.iter().map(zeros).collect();
            self.p = self.problems.iter().map(zeros).collect();
        }
        if before == 0.0 {
            // Divergence-free already: p = 0 is the solution.
            self.pressure.fill(0.0);
            self.p.iter_mut().for_each(|p| p.fill(0.0));
        } else {
            // Below f32's resolution of the velocity a residual is noise.
            let floor = 8.0 * f32::EPSILON * largest;
            let target = (tolerance as f32 * before).max(floor);
            self.gather(scratch);
            let mut i = 0;
            while i < self.problems.len() {
                let solver = &self.problems[i].solver;
                // Two sub-lattices of one shape solved directly go through
                // together (the real and imaginary parts of one solve);
                // with no iterations allowed, each is left as it is.
                let pair = max_iterations > 0
                    && i + 1 < self.problems.len()
                    && self.problems[i].ends == self.problems[i + 1].ends
                    && solver.dims() == self.problems[i + 1].solver.dims();
                if pair {
                    let [p1, p2] = &mut self.p[i..i + 2] else { unreachable!() };
                    let fs = [&self.f[i][..], &self.f[i + 1][..]];
                    // Exact to rounding; the residual is the divergence
                    // left, measured below.
                    if solver.solve_two_directly(&mut self.ws, fs, [p1, p2]) {
                        stats.iterations = stats.iterations.max(1);
                        i += 2;
                        continue;
                    }
                }
                let s = solver.solve(&mut self.ws, &self.f[i], &mut self.p[i], 4.0 * target, max_iterations);
                stats.iterations = stats.iterations.max(s.iterations);
                stats.residual = stats.residual.max(s.residual / (4.0 * before));
                i += 1;
            }
            self.scatter();
            self.correct(v);
        }
        stats.divergence = self.divergence(v, scratch).0;
        if before > 0.0 && self.problems.iter().any(|p| p.solver.is_direct()) {
            // A direct solve's residual (f − Δp on its sub-lattice) is
            // 4·∇·v after the correction, cell for cell.
            stats.residual = stats.residual.max(stats.divergence / before);
        }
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
    let projection = workspace(f.workspace, || Projection::new(edges));
    if projection.edges != Some(edges) {
        *projection = Projection::new(edges);
    }
    // The stencil takes the walls' normal velocity as zero.
    zero_normal_velocity(&mut f.state.velocity, edges);
    let s = f.settings;
    projection.project(
        &mut f.state.velocity,
        f.scratch_scalar,
        s.effect.pressure_projection.projection_tolerance,
        s.effect.pressure_projection.projection_iterations,
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::poisson::tests::noise;
    use Boundaries::*;

    fn edges(dims: [usize; 3], kind: Boundaries) -> [Edge; 3] {
        Edge::of(dims, kind)
    }

    #[test]
    fn the_memory_bound_holds() {
        for dims in [[4, 4, 4], [33, 17, 9], [31, 31, 31], [96, 96, 40], [1, 64, 3], [2, 3, 2]] {
            for kind in [Walls, Periodic, Open] {
                let floats = Projection::new(edges(dims, kind)).floats();
                let cells: usize = dims.iter().product();
                assert!(floats * 4 <= MAX_BYTES_PER_CELL * cells, "{dims:?} {kind:?}: {floats} floats");
            }
        }
    }

    /// A random velocity with the walls' normal velocity zero.
    fn random_velocity(e: [Edge; 3], seed: u64) -> Vec<[f32; 3]> {
        let n: usize = e.iter().map(|e| e.n).product();
        let r = noise(3 * n, seed);
        let mut v: Vec<[f32; 3]> = (0..n).map(|c| [r[3 * c], r[3 * c + 1], r[3 * c + 2]]).collect();
        zero_normal_velocity(&mut v, e);
        v
    }

    fn project(v: &[[f32; 3]], e: [Edge; 3], tol: f64, iterations: usize) -> (Vec<[f32; 3]>, StepStats) {
        let mut proj = Projection::new(e);
        let mut v = v.to_vec();
        let mut scratch = vec![0.0; v.len()];
        let stats = proj.project(&mut v, &mut scratch, tol, iterations);
        (v, stats)
    }

    /// The divergence as the shape measure takes it from an exported
    /// velocity: central differences inside, one-sided at a wall or open
    /// face, wrapped round a periodic axis; None on an open face, which
    /// the projection does not constrain.
    fn measured(v: &[[f32; 3]], e: [Edge; 3]) -> Vec<Option<f64>> {
        let dims = e.map(|e| e.n);
        let at = |c: [usize; 3]| c[0] + dims[0] * (c[1] + dims[1] * c[2]);
        (0..v.len())
            .map(|n| {
                let c = [n % dims[0], (n / dims[0]) % dims[1], n / (dims[0] * dims[1])];
                let mut sum = 0.0f64;
                for a in 0..3 {
                    let (len, i) = (dims[a], c[a]);
                    if len == 1 {
                        continue;
                    }
                    let u = |i: usize| {
                        let mut d = c;
                        d[a] = i;
                        v[at(d)][a] as f64
                    };
                    sum += if e[a].wraps() {
                        (u((i + 1) % len) - u((i + len - 1) % len)) / 2.0
                    } else if e[a].kind == Open && (i == 0 || i == len - 1) {
                        return None;
                    } else if i == 0 {
                        u(1) - u(0)
                    } else if i == len - 1 {
                        u(len - 1) - u(len - 2)
                    } else {
                        (u(i + 1) - u(i - 1)) / 2.0
                    };
                }
                Some(sum)
            })
            .collect()
    }

    fn worst(d: &[Option<f64>]) -> f64 {
        d.iter().flatten().fold(0.0, |m, v| m.max(v.abs()))
    }

    /// Solves a consistent, possibly singular system: Gaussian elimination
    /// with full pivoting, free unknowns set to 0.
    fn solve_consistent(mut a: Vec<Vec<f64>>, mut b: Vec<f64>) -> Vec<f64> {
        let (rows, cols) = (a.len(), a[0].len());
        let scale = a.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut order: Vec<usize> = (0..cols).collect();
        let mut rank = 0;
        while rank < rows.min(cols) {
            let mut best = (rank, rank, 0.0f64);
            for (r, row) in a.iter().enumerate().skip(rank) {
                for (c, v) in row.iter().enumerate().skip(rank) {
                    if v.abs() > best.2 {
                        best = (r, c, v.abs());
                    }
                }
            }
            if best.2 < 1e-10 * scale {
                break;
            }
            a.swap(rank, best.0);
            b.swap(rank, best.0);
            for row in a.iter_mut() {
                row.swap(rank, best.1);
            }
            order.swap(rank, best.1);
            for r in rank + 1..rows {
                let f = a[r][rank] / a[rank][rank];
                if f != 0.0 {
                    for c in rank..cols {
                        a[r][c] -= f * a[rank][c];
                    }
                    b[r] -= f * b[rank];
                }
            }
            rank += 1;
        }
        let bs = b.iter().fold(1e-30f64, |m, v| m.max(v.abs()));
        assert!(b[rank..].iter().all(|v| v.abs() <= 1e-9 * bs), "the system is consistent");
        let mut y = vec![0.0; cols];
        for k in (0..rank).rev() {
            let s: f64 = (k + 1..rank).map(|j| a[k][j] * y[j]).sum();
            y[k] = (b[k] - s) / a[k][k];
        }
        let mut x = vec![0.0; cols];
        for (k, &c) in order.iter().enumerate() {
            x[c] = y[k];
        }
        x
    }

    /// The projection written out densely from its definition: p on every
    /// cell but the open faces' (0 there), ∇p by central differences with p
    /// even about a wall cell and odd about an open face cell, ∇·v by central
    /// differences with the normal velocity odd about a wall cell, one
    /// equation per constrained cell; v − ∇p for the p that solves them.
    fn dense_projection(v: &[[f32; 3]], e: [Edge; 3]) -> Vec<[f64; 3]> {
        let dims = e.map(|e| e.n);
        let n = v.len();
        let coords = |n: usize| [n % dims[0], (n / dims[0]) % dims[1], n / (dims[0] * dims[1])];
        let at = |c: [usize; 3]| c[0] + dims[0] * (c[1] + dims[1] * c[2]);
        let face = |c: [usize; 3]| {
            (0..3).any(|a| e[a].kind == Open && dims[a] > 1 && (c[a] == 0 || c[a] == dims[a] - 1))
        };
        // The value past an end, as (cell, sign).
        let neighbour = |c: [usize; 3], a: usize, d: isize, wall_sign: f64, open_sign: f64| -> (usize, f64) {
            let len = dims[a] as isize;
            let j = c[a] as isize + d;
            let mut o = c;
            if (0..len).contains(&j) {
                o[a] = j as usize;
                return (at(o), 1.0);
            }
            if e[a].wraps() {
                o[a] = j.rem_euclid(len) as usize;
                return (at(o), 1.0);
            }
            o[a] = (c[a] as isize - d).clamp(0, len - 1) as usize;
            (at(o), if e[a].kind == Walls { wall_sign } else { open_sign })
        };
        let grad = |p: &[f64]| -> Vec<[f64; 3]> {
            (0..n)
                .map(|m| {
                    let c = coords(m);
                    std::array::from_fn(|a| {
                        if dims[a] == 1 {
                            return 0.0;
                        }
                        let (hi, sh) = neighbour(c, a, 1, 1.0, -1.0);
                        let (lo, sl) = neighbour(c, a, -1, 1.0, -1.0);
                        (sh * p[hi] - sl * p[lo]) / 2.0
                    })
                })
                .collect()
        };
        let rows: Vec<usize> = (0..n).filter(|&m| !face(coords(m))).collect();
        let div = |u: &[[f64; 3]]| -> Vec<f64> {
            rows.iter()
                .map(|&m| {
                    let c = coords(m);
                    (0..3)
                        .filter(|&a| dims[a] > 1)
                        .map(|a| {
                            let (hi, sh) = neighbour(c, a, 1, -1.0, 1.0);
                            let (lo, sl) = neighbour(c, a, -1, -1.0, 1.0);
                            (sh * u[hi][a] - sl * u[lo][a]) / 2.0
                        })
                        .sum()
                })
                .collect()
        };
        let mut matrix = vec![vec![0.0; rows.len()]; rows.len()];
        for (col, &m) in rows.iter().enumerate() {
            let mut unit = vec![0.0; n];
            unit[m] = 1.0;
            for (r, value) in div(&grad(&unit)).into_iter().enumerate() {
                matrix[r][col] = value;
            }
        }
        let v64: Vec<[f64; 3]> = v.iter().map(|c| c.map(|x| x as f64)).collect();
        let sol = solve_consistent(matrix, div(&v64));
        let mut p = vec![0.0; n];
        for (k, &m) in rows.iter().enumerate() {
            p[m] = sol[k];
        }
        let g = grad(&p);
        (0..n).map(|m| std::array::from_fn(|a| v64[m][a] - g[m][a])).collect()
    }

    #[test]
    fn matches_a_dense_projection_for_every_boundary() {
        for dims in [[6, 5, 4], [5, 7, 3], [4, 1, 5]] {
            for kind in [Walls, Periodic, Open] {
                let e = edges(dims, kind);
                let v = random_velocity(e, 3);
                let (got, stats) = project(&v, e, 1e-6, 500);
                let want = dense_projection(&v, e);
                for (n, (g, w)) in got.iter().zip(&want).enumerate() {
                    for a in 0..3 {
                        assert!(
                            (g[a] as f64 - w[a]).abs() <= 1e-5,
                            "{dims:?} {kind:?} cell {n} axis {a}: {} vs {} ({stats:?})",
                            g[a],
                            w[a]
                        );
                    }
                }
                let d = worst(&measured(&got, e));
                assert!(d <= 1e-5, "{dims:?} {kind:?}: measured divergence {d}");
                assert!((stats.divergence as f64 - d).abs() <= 1e-6, "reported {} vs {d}", stats.divergence);
            }
        }
    }

    #[test]
    fn a_random_field_leaves_at_most_1e_minus_3_of_divergence() {
        for dims in [[24, 20, 16], [17, 13, 11], [32, 9, 23]] {
            for kind in [Walls, Periodic, Open] {
                let e = edges(dims, kind);
                let v = random_velocity(e, 7);
                let before = worst(&measured(&v, e));
                let (got, stats) = project(&v, e, 1e-4, 100);
                let after = worst(&measured(&got, e));
                println!("{dims:?} {kind:?}: max |div| {before:.3} -> {after:.2e}, {stats:?}");
                assert!(after <= 1e-3 && after <= 1e-4 * before * 1.01 + 1e-6, "{dims:?} {kind:?}: {after}");
                assert!(stats.iterations < 20, "{stats:?}");
                assert!((stats.divergence_before as f64 - before).abs() <= 1e-5 * before);
                // Walls still let nothing through.
                let mut walled = got.clone();
                zero_normal_velocity(&mut walled, e);
                assert_eq!(walled, got, "{dims:?} {kind:?}");
            }
        }
    }

    /// A flow round vertical axes from a stream function ψ (zero on the
    /// walls): v = (∂ψ/∂y, −∂ψ/∂x, 0) by the projection's own central
    /// differences is divergence-free, so it comes back unchanged.
    #[test]
    fn a_divergence_free_field_is_left_unchanged() {
        let dims = [12, 10, 6];
        for kind in [Walls, Periodic] {
            let e = edges(dims, kind);
            let [nx, ny, nz] = dims;
            let mut psi = noise(nx * ny * nz, 4);
            let at = |x: usize, y: usize, z: usize| x + nx * (y + ny * z);
            if kind == Walls {
                for z in 0..nz {
                    for y in 0..ny {
                        for x in 0..nx {
                            if x == 0 || y == 0 || x == nx - 1 || y == ny - 1 {
                                psi[at(x, y, z)] = 0.0;
                            }
                        }
                    }
                }
            }
            // ψ is odd about the walls (zero there).
            let value = |x: isize, y: isize, z: usize| -> f32 {
                let fold = |i: isize, n: usize| -> (usize, f32) {
                    let n = n as isize;
                    match kind {
                        Periodic => (i.rem_euclid(n) as usize, 1.0),
                        _ if i < 0 => ((-i) as usize, -1.0),
                        _ if i >= n => ((2 * (n - 1) - i) as usize, -1.0),
                        _ => (i as usize, 1.0),
                    }
                };
                let ((x, sx), (y, sy)) = (fold(x, nx), fold(y, ny));
                sx * sy * psi[at(x, y, z)]
            };
            let mut v = vec![[0.0f32; 3]; nx * ny * nz];
            for z in 0..nz {
                for y in 0..ny as isize {
                    for x in 0..nx as isize {
                        v[at(x as usize, y as usize, z)] = [
                            (value(x, y + 1, z) - value(x, y - 1, z)) / 2.0,
                            -(value(x + 1, y, z) - value(x - 1, y, z)) / 2.0,
                            0.0,
                        ];
                    }
                }
            }
            assert!(worst(&measured(&v, e)) < 1e-6, "{kind:?}: the field is divergence-free");
            let (got, stats) = project(&v, e, 1e-4, 100);
            let change = got
                .iter()
                .zip(&v)
                .flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs()))
                .fold(0.0, f32::max);
            assert!(change <= 1e-6, "{kind:?}: changed by {change} ({stats:?})");
        }
        // Open faces: projecting twice changes little the second time.
        let e = edges(dims, Open);
        let (once, _) = project(&random_velocity(e, 5), e, 1e-5, 100);
        let (twice, _) = project(&once, e, 1e-5, 100);
        let change = once
            .iter()
            .zip(&twice)
            .flat_map(|(a, b)| (0..3).map(move |k| (a[k] - b[k]).abs()))
            .fold(0.0, f32::max);
        assert!(change <= 1e-4, "open: changed by {change}");
    }

    #[test]
    fn tiny_and_thin_lattices_work() {
        for dims in [[4, 4, 4], [1, 1, 7], [8, 1, 6], [5, 7, 1], [2, 2, 2], [1, 1, 1], [3, 3, 3], [2, 9, 2]] {
            for kind in [Walls, Periodic, Open] {
                let e = edges(dims, kind);
                let v = random_velocity(e, 2);
                let (got, stats) = project(&v, e, 1e-4, 100);
                assert!(got.iter().flatten().all(|x| x.is_finite()), "{dims:?} {kind:?}");
                let after = worst(&measured(&got, e));
                assert!(after <= 1e-3, "{dims:?} {kind:?}: {after} ({stats:?})");
            }
        }
    }

    #[test]
    fn the_last_pressure_is_the_next_warm_start() {
        // Walls: the sub-lattices iterate (periodic sides are solved at once).
        let e = edges([20, 18, 12], Walls);
        let v = random_velocity(e, 8);
        let mut proj = Projection::new(e);
        let mut scratch = vec![0.0; v.len()];
        let mut first = v.clone();
        let a = proj.project(&mut first, &mut scratch, 1e-4, 100);
        // The same divergence again: last step's pressure already removes it.
        let mut again = v.clone();
        let b = proj.project(&mut again, &mut scratch, 1e-4, 100);
        assert!(a.iterations > 2 && b.iterations == 0, "{a:?} then {b:?}");
        let change =
            first.iter().flatten().zip(again.iter().flatten()).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(change <= 1e-6, "the same result: {change}");
        let r = proj.report(&crate::scene::SimulationSettings::default()).unwrap();
        assert_eq!((r.steps, r.last, r.worst.iterations), (2, b, a.iterations));
    }

    #[test]
    fn one_and_two_threads_give_identical_bits() {
        for kind in [Walls, Periodic, Open] {
            let e = edges([40, 33, 20], kind);
            let v = random_velocity(e, 12);
            let run = |threads: usize| {
                let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
                pool.install(|| project(&v, e, 1e-4, 100))
            };
            let (a, sa) = run(1);
            let (b, sb) = run(2);
            assert_eq!(sa, sb);
            assert!(
                a.iter().flatten().zip(b.iter().flatten()).all(|(x, y)| x.to_bits() == y.to_bits()),
                "{kind:?}"
            );
        }
    }
}
