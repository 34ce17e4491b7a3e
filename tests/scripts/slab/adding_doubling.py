"""Adding-doubling reference for a homogeneous plane-parallel slab with a
Henyey-Greenstein phase function, lit by a collimated beam (issue 15).

Independent of the Rust light stage: numpy only, its own quadrature and its
own phase-function treatment. No delta-M scaling and no Legendre truncation:
the azimuth-averaged redistribution function is integrated numerically from
the full HG phase function.

Model (the same as src/light/model.rs, in a slab): extinction optical
thickness tau, single-scattering albedo `albedo`, HG asymmetry g, phase
function normalised to 1 over the sphere, a black (non-reflecting) lower
boundary, no light from above but the beam, which crosses the top with
cosine mu0 and flux F0 per unit area normal to it. Outputs, all per unit
incident flux mu0*F0 on a horizontal plane:

  R          upward diffuse flux at the top,
  T_direct   exp(-tau/mu0), the unscattered beam at the bottom,
  T_diffuse  downward diffuse flux at the bottom,
  T          T_direct + T_diffuse.

Method (Hansen & Travis 1974, Space Sci. Rev. 16, 527, sec. 3; Wiscombe 1976,
JQSRT 16, 637 for the diamond initialisation; van de Hulst 1980, "Multiple
Light Scattering", ch. 4):

- mu in (0, 1] on Gauss-Legendre nodes mu_i, weights w_i (one set per
  hemisphere: a "double-Gauss" quadrature);
- only the azimuthal mean (Fourier order m = 0) of the radiance is needed for
  fluxes. Its redistribution function
      h(mu, mu') = integral over phi of p(cos Theta) dphi,
      cos Theta = +-mu mu' + sqrt(1 - mu^2) sqrt(1 - mu'^2) cos phi
  (+ for two directions in the same hemisphere, - for opposite ones) is
  integrated numerically with the trapezoid rule in phi, which converges
  exponentially for a smooth periodic integrand;
- the mu-quadrature of h does not integrate a g = 0.85 peak exactly: each
  row's sum sum_j w_j (h+_ij + h-_ij) is brought to 1 by adjusting the
  diagonal forward element h+_ii (the forward peak; keeps h symmetric) and
  the beam's column is rescaled, so that albedo 1 conserves energy exactly.
  The raw error is printed by --self-test; it falls with the stream count
  and --self-test shows the answers do not move at the default count;
- a thin layer of thickness d = tau/2^n (d <= 1e-5... see `thin_layer`) is
  solved with the diamond (trapezoid) rule, with the beam's source
  integrated exactly over the layer; then the layer is doubled n times.

Usage:
  /usr/bin/python3 adding_doubling.py --self-test
  /usr/bin/python3 adding_doubling.py [--streams N] TAU:ALBEDO:G:MU0 ...
prints one JSON object per case (a JSON list), e.g.
  [{"tau": 10.0, "albedo": 0.9, "g": 0.85, "mu0": 1.0, "R": ..., "T": ...,
    "T_diffuse": ..., "T_direct": ...}]
"""

import json
import math
import sys

import numpy as np

DEFAULT_STREAMS = 96  # Gauss nodes per hemisphere
PHI_POINTS = 4096  # trapezoid points in azimuth over [0, 2pi)
THIN = 1e-6  # largest optical thickness of the initial layer


def hg(g, cos_theta):
    d = 1.0 + g * g - 2.0 * g * cos_theta
    return (1.0 - g * g) / (4.0 * math.pi * d * np.sqrt(d))


def azimuth_averaged(g, mu_a, mu_b, same):
    """h(mu_a, mu_b) = integral_0^2pi p dphi for every pair (matrix)."""
    phi = 2.0 * math.pi * np.arange(PHI_POINTS) / PHI_POINTS
    cphi = np.cos(phi)
    sa = np.sqrt(np.clip(1.0 - mu_a * mu_a, 0.0, None))
    sb = np.sqrt(np.clip(1.0 - mu_b * mu_b, 0.0, None))
    sign = 1.0 if same else -1.0
    out = np.empty((len(mu_a), len(mu_b)))
    for i in range(len(mu_a)):
        c = sign * mu_a[i] * mu_b[:, None] + sa[i] * sb[:, None] * cphi[None, :]
        out[i] = hg(g, np.clip(c, -1.0, 1.0)).mean(axis=1) * 2.0 * math.pi
    return out


class Slab:
    def __init__(self, albedo, g, mu0, streams=DEFAULT_STREAMS):
        x, w = np.polynomial.legendre.leggauss(streams)
        self.mu = 0.5 * (x + 1.0)
        self.w = 0.5 * w
        self.albedo, self.g, self.mu0 = albedo, g, mu0
        hp = azimuth_averaged(g, self.mu, self.mu, True)
        hm = azimuth_averaged(g, self.mu, self.mu, False)
        rows = (hp + hm) @ self.w
        self.raw_normalisation_error = float(np.max(np.abs(rows - 1.0)))
        hp[np.diag_indices(streams)] += (1.0 - rows) / self.w
        self.hp, self.hm = hp, hm
        m0 = np.array([mu0])
        bp = azimuth_averaged(g, self.mu, m0, True)[:, 0]
        bm = azimuth_averaged(g, self.mu, m0, False)[:, 0]
        s = (bp + bm) @ self.w
        self.raw_beam_normalisation_error = float(abs(s - 1.0))
        self.bp, self.bm = bp / s, bm / s

    def thin_layer(self, d):
        """R, T (intensity to intensity, weights inside) and the beam's
        diffuse sources U (up at the top), D (down at the bottom) per unit
        beam flux F0 at the top, for a layer of optical thickness d."""
        n = len(self.mu)
        I = np.eye(n)
        Minv = np.diag(1.0 / self.mu)
        W = np.diag(self.w)
        a = self.albedo
        A = 0.5 * d * Minv @ (I - a * self.hp @ W)
        B = 0.5 * d * Minv @ (a * self.hm @ W)
        big = np.block([[I + A, -B], [-B, I + A]])
        # Diamond rule: d1 - d0 = -A(d0 + d1) + B(u0 + u1),
        #               u1 - u0 = A(u0 + u1) - B(d0 + d1) - src_up,
        # with the incident d0 given and u1 = 0 (nothing from below).
        rhs = np.vstack([I - A, B])
        sol = np.linalg.solve(big, rhs)
        T, R = sol[:n], sol[n:]
        # The beam's source, integrated exactly over the layer:
        # albedo * F0 * exp(-t/mu0) * h / (2 pi) per unit tau, divided by mu.
        depth = self.mu0 * (-math.expm1(-d / self.mu0))
        q = a * depth / (2.0 * math.pi) / self.mu
        src = np.concatenate([q * self.bp, q * self.bm])
        sol = np.linalg.solve(big, src)
        D, U = sol[:n], sol[n:]
        return R, T, U, D

    def solve(self, tau):
        if tau <= 0.0:
            return dict(R=0.0, T=1.0, T_diffuse=0.0, T_direct=1.0)
        doublings = max(0, math.ceil(math.log2(tau / THIN)))
        d = tau / 2.0**doublings
        R, T, U, D = self.thin_layer(d)
        I = np.eye(len(self.mu))
        for _ in range(doublings):
            E = math.exp(-d / self.mu0)  # the beam across one layer
            X = np.linalg.inv(I - R @ R)
            down = X @ (D + E * (R @ U))  # down at the interface
            up = E * U + R @ down  # up at the interface
            U, D = U + T @ up, E * D + T @ down
            R, T = R + T @ X @ R @ T, T @ X @ T
            d *= 2.0
        flux = lambda v: 2.0 * math.pi * float(np.sum(self.w * self.mu * v)) / self.mu0
        direct = math.exp(-tau / self.mu0)
        r, td = flux(U), flux(D)
        return dict(R=r, T=td + direct, T_diffuse=td, T_direct=direct)


def case(tau, albedo, g, mu0, streams=DEFAULT_STREAMS):
    out = dict(tau=tau, albedo=albedo, g=g, mu0=mu0, streams=streams)
    out.update(Slab(albedo, g, mu0, streams).solve(tau))
    return out


# Published values for --self-test. DISORT's test problems (Stamnes, Tsay,
# Wiscombe & Jayaweera 1988, Appl. Opt. 27, 2502; the DISORT 2 distribution's
# disotest), whose answers reproduce van de Hulst (1980), "Multiple Light
# Scattering", vol. 1 table 12 (isotropic) and vol. 2 table 37 (HG g 0.75).
# Transcribed from the C port's tests, github.com/zoeyzyhu/pydisort,
# tests/reference/test_problem_01_isotropic.py (test problems 1a, 1b, 1d, 1e:
# umu0 0.1, fbeam pi/0.1, so the incident flux mu0*F0 is pi) and
# tests/reference/test_problem_03_henyey_greenstein.py (3a, 3b: umu0 1,
# fbeam pi). Each entry: tau, albedo, g, mu0, upward flux at the top,
# total (direct + diffuse) downward flux at the bottom, both / pi, and the
# streams per hemisphere to compare at (None: this script's default).
#
# 1a and 1b (a thin layer under a grazing beam) carry DISORT's own 16-stream
# quadrature error: with 8 nodes per hemisphere (DISORT's 16 streams) this
# script gives DISORT's R to 1e-6 (0.0254473 and 0.134620), converged (96
# per hemisphere) it gives 0.0254240 and 0.134604, 0.09% and 0.01% lower.
# So they are compared at 8 per hemisphere; the others at the default.
PI = math.pi
PUBLISHED = [
    ("DISORT 1a (VH1 table 12)", 0.03125, 0.2, 0.0, 0.1, 0.0799451 / PI, 2.37785 / PI, 8),
    ("DISORT 1b (VH1 table 12)", 0.03125, 1.0, 0.0, 0.1, 0.422922 / PI, 2.71867 / PI, 8),
    ("DISORT 1d (VH1 table 12)", 32.0, 0.2, 0.0, 0.1, 0.259686 / PI, 0.0, None),
    ("DISORT 1e (VH1 table 12)", 32.0, 1.0, 0.0, 0.1, 3.0739 / PI, 0.0676954 / PI, None),
    ("DISORT 3a (VH2 table 37)", 1.0, 1.0, 0.75, 1.0, 0.247374 / PI, (1.15573 + 1.73849) / PI, None),
    ("DISORT 3b (VH2 table 37)", 8.0, 1.0, 0.75, 1.0, 1.59096 / PI, (1.05389e-03 + 1.54958) / PI, None),
]


def self_test():
    failures = []

    def check(name, got, want, tol, absolute=False):
        err = abs(got - want) if absolute else abs(got - want) / max(abs(want), 1e-300)
        ok = err <= tol
        print(f"  {'ok  ' if ok else 'FAIL'} {name}: {got:.6g} vs {want:.6g} ({'abs' if absolute else 'rel'} err {err:.2e} <= {tol:g})")
        if not ok:
            failures.append(name)

    print("published values (DISORT test problems = van de Hulst 1980 tables):")
    for name, tau, a, g, mu0, r, t, streams in PUBLISHED:
        c = case(tau, a, g, mu0, streams=streams or DEFAULT_STREAMS)
        check(f"{name} R", c["R"], r, 2e-4 if r > 0.01 else 5e-6, absolute=r <= 0.01)
        if t > 0.0:
            check(f"{name} T", c["T"], t, 2e-4)
        else:
            check(f"{name} T", c["T"], 0.0, 1e-9, absolute=True)

    print("exact limits:")
    for tau in (0.1, 1.0, 10.0, 100.0):
        for mu0 in (1.0, 0.5):
            c = case(tau, 0.0, 0.85, mu0)
            check(f"albedo 0, tau {tau}, mu0 {mu0}: R = 0", c["R"], 0.0, 1e-14, absolute=True)
            check(f"albedo 0, tau {tau}, mu0 {mu0}: T = exp(-tau/mu0)", c["T"], math.exp(-tau / mu0), 1e-10, absolute=True)
            c = case(tau, 1.0, 0.85, mu0)
            # Exact for the diamond rule; what is left is rounding, which
            # grows with the doublings.
            check(f"albedo 1, tau {tau}, mu0 {mu0}: R + T = 1", c["R"] + c["T"], 1.0, 1e-6, absolute=True)

    print("convergence in streams and initial layer at g 0.85 (the issue's cases):")
    global THIN
    for tau in (1.0, 10.0, 100.0):
        for a in (0.9, 0.999):
            for mu0 in (1.0, 0.5):
                base = case(tau, a, 0.85, mu0)
                fine = case(tau, a, 0.85, mu0, streams=2 * DEFAULT_STREAMS)
                keep, THIN = THIN, THIN / 8.0
                thin = case(tau, a, 0.85, mu0)
                THIN = keep
                for q in ("R", "T"):
                    w = fine[q]
                    name = f"tau {tau} albedo {a} mu0 {mu0} {q}"
                    check(f"{name}, {DEFAULT_STREAMS} vs {2 * DEFAULT_STREAMS} streams", base[q], w, 1e-4, absolute=w < 1e-6)
                    check(f"{name}, initial layer /8", thin[q], base[q], 1e-5, absolute=w < 1e-6)
    s = Slab(0.999, 0.85, 1.0)
    print(f"  raw row normalisation error of h at {DEFAULT_STREAMS} streams, g 0.85: {s.raw_normalisation_error:.2e} (beam column {s.raw_beam_normalisation_error:.2e})")
    if failures:
        print(f"{len(failures)} check(s) failed: {failures}")
        return 1
    print("all checks passed")
    return 0


def main(argv):
    if "--self-test" in argv:
        return self_test()
    streams = DEFAULT_STREAMS
    specs = []
    it = iter(argv)
    for a in it:
        if a == "--streams":
            streams = int(next(it))
        else:
            specs.append([float(v) for v in a.split(":")])
    if not specs:
        print(__doc__)
        return 2
    print(json.dumps([case(*s, streams=streams) for s in specs]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
