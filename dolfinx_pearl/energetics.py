"""Sharp-interface energetics of pearl chains (Campelo & Hernandez-Machado, PRL 99 088101, Fig. 4c).

Pure numpy (no dolfinx/ufl/petsc4py/gmsh, no scipy).  Canham-Helfrich energy with kappa = 1,

    H = kappa/2 * int (2H - C0)^2 dS,   sphere  R: 8 pi kappa (1 - C0 R/2)^2,
                                          cylinder r, length L: pi kappa L (1 - C0 r)^2 / r.

Units: lambda = V/A = 1.  A chain of N equal spheres of radius R has lambda = R/3, so R_hom = 3 and
C0 = 2/3 is the zero-energy (Delaunay) chain; the total area and volume are A = V = 36 pi N.

Inhomogeneous configuration: n equal small spheres of radius r_s plus ONE large sphere R_L with
exactly the same area and volume,

    n r_s^2 + R_L^2 = 9 N,     n r_s^3 + R_L^3 = 27 N.                              (*)

Facts used below (derived in the docstrings, checked by the tests):
  * For integer n, (*) has two equations for two unknowns: (r_s, R_L) is FIXED by n, there is no
    free small radius left.  A genuinely inhomogeneous solution (r_s < 3 < R_L) exists iff n >= N
    (n = N-1 only gives back the homogeneous chain) and it is unique; it does not depend on C0.
  * Since sum R_i^2 is fixed by the area, E = 8 pi [M - C0 sum R_i + C0^2 A/(16 pi)] for M spheres,
    so for a fixed configuration  dE(C0) = 8 pi [(N - M) + C0 (S - 3N)],  S = n r_s + R_L,
    is LINEAR in C0 with a negative intercept (M = n + 1 > N).

Sign convention: dE = E_hom - E_inh.  dE > 0 means the inhomogeneous chain is favoured.  The
critical C0c is the first C0 > 2/3 at which dE becomes positive (infimum of {C0 > 2/3: dE > 0}).

Variants of the inhomogeneous energy E_inh(C0):
  "paper"      Tsafrir/Campelo picture: the small spheres are (as close as possible to) zero-energy
               Helfrich spheres r_s = 2/C0.  Integer n, both constraints exact: pick the n whose
               constrained r_s(n) is closest to 2/C0 (equivalently: the smallest bending energy per
               small sphere, since |1 - C0 r/2| = C0/2 |2/C0 - r|).  dE is piecewise linear with
               jumps where the chosen n changes, so it can dip below zero again just above C0c
               (see paper_crossings; e.g. N = 8: + at 1.0598, - at 1.0791, + at 1.0811).
  "optimised"  Integer n, both constraints exact, n chosen to minimise E_inh (the only freedom
               left by (*), see above).  dE = max_n dE_n is convex and increasing.
  "continuum"  Reference only: r_s = 2/C0 exactly and a NON-integer n (both constraints exact).
               Closed form: C0c = (2/3)(1 + N^(-1/4)).  Likely what a smooth Fig. 4c curve is.
"""
from __future__ import annotations

import csv
import math
import pathlib

import numpy as np

LAMBDA = 1.0                     # V/A, the length unit
R_HOM = 3.0 * LAMBDA             # radius of the homogeneous spheres (lambda = R/3)
C0_CHAIN = 2.0 / (3.0 * LAMBDA)  # zero-energy spontaneous curvature of the sphere chain
VARIANTS = ("paper", "optimised", "continuum")

_BISECT_ITERS = 200
_FAMILY_CACHE: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


# --------------------------------------------------------------------------- basic energies
def helfrich_sphere_energy(R, c0, kappa=1.0):
    """8 pi kappa (1 - c0 R/2)^2: (kappa/2)(2/R - c0)^2 * 4 pi R^2.  Zero at R = 2/c0."""
    R = np.asarray(R, dtype=float)
    return 8.0 * math.pi * kappa * (1.0 - 0.5 * np.asarray(c0, dtype=float) * R) ** 2


def helfrich_cylinder_energy(r, L, c0, kappa=1.0):
    """pi kappa L (1 - c0 r)^2 / r: (kappa/2)(1/r - c0)^2 * 2 pi r L.  Zero at r = 1/c0."""
    r = np.asarray(r, dtype=float)
    c0 = np.asarray(c0, dtype=float)
    return math.pi * kappa * np.asarray(L, dtype=float) * (1.0 - c0 * r) ** 2 / r


def homogeneous_energy(c0, n_spheres=8):
    """N equal spheres of radius 3 lambda: N * 8 pi (1 - 3 c0/2)^2 (zero at c0 = 2/3)."""
    return n_spheres * helfrich_sphere_energy(R_HOM, c0)


def total_area_volume(n_spheres):
    """Area and volume of the homogeneous chain, A = N 4 pi R^2, V = N (4/3) pi R^3 (A = V at lambda=1)."""
    return (n_spheres * 4.0 * math.pi * R_HOM**2, n_spheres * 4.0 / 3.0 * math.pi * R_HOM**3)


def constraint_residuals(n, r_s, R_L, n_spheres):
    """Relative area and volume mismatch of n spheres r_s + one sphere R_L against the homogeneous chain."""
    A, V = total_area_volume(n_spheres)
    n, r_s, R_L = (np.asarray(v, dtype=float) for v in (n, r_s, R_L))
    a = n * 4.0 * math.pi * r_s**2 + 4.0 * math.pi * R_L**2
    v = n * 4.0 / 3.0 * math.pi * r_s**3 + 4.0 / 3.0 * math.pi * R_L**3
    return (a - A) / A, (v - V) / V


# --------------------------------------------------------------------------- configurations
def _solve_family(n_spheres, n_max):
    """(n, r_s, R_L) for integer n = N..n_max solving (*) with r_s < R_L.

    Scaled radii x = r_s/3, y = R_L/3:  n x^2 + y^2 = N,  f(x) = n x^3 + (N - n x^2)^(3/2) - N = 0.
    Along the area constraint df/dx = 3 n x (x - y), so f decreases on (0, x_eq), x_eq = sqrt(N/(n+1))
    (equal radii), with f(0) = N^(3/2) - N > 0 and f(x_eq) = N^(3/2)/sqrt(n+1) - N < 0 iff n >= N.
    Hence one root, found by bisection; y from the area constraint (exact), volume to round-off.
    """
    N = int(n_spheres)
    n = np.arange(N, int(n_max) + 1, dtype=float)
    lo = np.zeros_like(n)
    hi = np.sqrt(N / (n + 1.0))
    for _ in range(_BISECT_ITERS):
        mid = 0.5 * (lo + hi)
        f = n * mid**3 + np.maximum(N - n * mid**2, 0.0) ** 1.5 - N
        lo = np.where(f > 0.0, mid, lo)
        hi = np.where(f > 0.0, hi, mid)
    x = 0.5 * (lo + hi)
    y = np.sqrt(N - n * x**2)
    return n.astype(int), R_HOM * x, R_HOM * y


def inhomogeneous_family(n_spheres, n_max):
    """Cached (n, r_s, R_L) arrays for n = N..n_max (C0-independent; see _solve_family)."""
    N = int(n_spheres)
    if N < 2:
        raise ValueError("need n_spheres >= 2")
    n_max = max(int(n_max), N)
    cached = _FAMILY_CACHE.get(N)
    if cached is None or cached[0][-1] < n_max:
        size = n_max if cached is None else max(n_max, 2 * cached[0][-1])
        cached = _solve_family(N, size)
        _FAMILY_CACHE[N] = cached
    k = n_max - N + 1
    return cached[0][:k], cached[1][:k], cached[2][:k]


def continuum_configuration(c0, n_spheres=8):
    """r_s = 2/c0 exactly, non-integer n.  Scaled x = 2/(3 c0), y = R_L/3 solve
    y^3 - x y^2 - N (1 - x) = 0 (n eliminated), n = (N - y^2)/x^2.  For x <= 1 the cubic has one
    root on (2x/3, sqrt(N)) (it decreases then increases from g(0) <= 0).  NaN for c0 < 2/3."""
    N = float(n_spheres)
    if c0 < C0_CHAIN:
        return math.nan, math.nan, math.nan
    x = 2.0 / (3.0 * c0)
    lo, hi = 2.0 * x / 3.0, math.sqrt(N)
    for _ in range(_BISECT_ITERS):
        mid = 0.5 * (lo + hi)
        if mid**3 - x * mid**2 - N * (1.0 - x) < 0.0:
            lo = mid
        else:
            hi = mid
    y = 0.5 * (lo + hi)
    return (N - y * y) / (x * x), R_HOM * x, R_HOM * y


# --------------------------------------------------------------------------- choosing n
def _linear_delta(n, r_s, R_L, c0, n_spheres):
    """dE_n(c0)/(8 pi) = (N - M) + c0 (S - 3N), M = n + 1, S = n r_s + R_L (exact identity)."""
    return (n_spheres - (n + 1.0)) + c0 * (n * r_s + R_L - R_HOM * n_spheres)


def _optimal_n_index(c0, n_spheres):
    """Index of the n >= N that maximises dE_n(c0) (i.e. minimises E_inh), with a rigorous cut-off.

    Cauchy-Schwarz: S <= sqrt(M sum R^2) = 3 sqrt(N M), so dE_M/(8 pi) <= U(s) = -s^2 + 3 c0 sqrt(N) s
    + N - 3 c0 N, s = sqrt(M), a downward parabola.  Every M beyond its upper root at level b (the best
    value seen) is worse, so scanning n up to that root is exhaustive.
    """
    N = n_spheres
    n, r, R = inhomogeneous_family(N, N + 1)
    best = _linear_delta(n[0], r[0], R[0], c0, N)
    s_star = 1.5 * c0 * math.sqrt(N)
    disc = s_star**2 + N - 3.0 * c0 * N - best
    n_max = N + 1 if disc <= 0.0 else max(N + 1, int(math.ceil((s_star + math.sqrt(disc)) ** 2)) + 1)
    n, r, R = inhomogeneous_family(N, n_max)
    d = _linear_delta(n, r, R, c0, N)
    return int(np.argmax(d)), (n, r, R)       # argmax: ties -> smallest n


def _paper_n_index(c0, n_spheres):
    """Index of the n whose constrained r_s(n) is closest to 2/c0 (r_s(n) decreases with n)."""
    N = n_spheres
    target = 2.0 / c0
    n_max = 2 * N
    while True:
        n, r, R = inhomogeneous_family(N, n_max)
        if r[-1] <= target:
            break
        n_max *= 2
    return int(np.argmin(np.abs(r - target))), (n, r, R)


def delta_energy(c0, n_spheres=8, variant="paper"):
    """dE = E_hom - E_inh (> 0: inhomogeneous favoured) at spontaneous curvature c0 (lambda = 1).

    Returns dict(dE, E_hom, E_inh, n_small, r_s, R_L, c0, n_spheres, variant); n_small is an int for
    "paper"/"optimised" and a float for the "continuum" reference variant.
    """
    c0 = float(c0)
    N = int(n_spheres)
    if c0 <= 0.0:
        raise ValueError("c0 must be positive")
    E_hom = float(homogeneous_energy(c0, N))
    if variant == "continuum":
        n_small, r_s, R_L = continuum_configuration(c0, N)
        E_inh = float(n_small * helfrich_sphere_energy(r_s, c0) + helfrich_sphere_energy(R_L, c0))
    elif variant in ("paper", "optimised"):
        pick = _paper_n_index if variant == "paper" else _optimal_n_index
        i, (n, r, R) = pick(c0, N)
        n_small, r_s, R_L = int(n[i]), float(r[i]), float(R[i])
        E_inh = float(n_small * helfrich_sphere_energy(r_s, c0) + helfrich_sphere_energy(R_L, c0))
    else:
        raise ValueError(f"unknown variant {variant!r}; expected one of {VARIANTS}")
    return dict(dE=E_hom - E_inh, E_hom=E_hom, E_inh=E_inh, n_small=n_small, r_s=r_s, R_L=R_L,
                c0=c0, n_spheres=N, variant=variant)


# --------------------------------------------------------------------------- critical c0
def critical_c0_continuum_exact(n_spheres):
    """Closed form for the continuum variant: dE = 0 <=> sqrt(N)(1 - x) = y - x; with the cubic this
    gives y^2 = sqrt(N), x = N^(1/4)/(N^(1/4) + 1), i.e. C0c = (2/3)(1 + N^(-1/4)) -> 2/3 as N -> oo."""
    return C0_CHAIN * (1.0 + float(n_spheres) ** -0.25)


def _critical_optimised(N):
    """dE_opt = max_n dE_n with every line increasing (S_n > 3N), so C0c = min_n c_n,
    c_n = (M - N)/(S_n - 3N).  Cauchy-Schwarz gives c_n >= (1 + sqrt(M/N))/3, increasing in M, so the
    scan stops once that bound exceeds the best c_n found."""
    n_max = 2 * N
    while True:
        n, r, R = inhomogeneous_family(N, n_max)
        slope = n * r + R - R_HOM * N
        c_n = np.where(slope > 0.0, (n + 1.0 - N) / np.where(slope > 0.0, slope, 1.0), np.inf)
        best = float(np.min(c_n))
        if (1.0 + math.sqrt((n_max + 2.0) / N)) / 3.0 >= best:
            return best
        n_max *= 2


def _paper_pieces(N, c0_cap=100.0):
    """Pieces of the paper variant above 2/3: n is chosen on (c_{n-1,n}, c_{n,n+1}] with switch points
    c_{n,n+1} = 4/(r_n + r_{n+1}) (r_s closest to 2/c0); on each piece dE is linear in c0.
    Yields (left, right, n, r_s, R_L) in increasing c0 until left >= c0_cap."""
    n_max = 4 * N
    k = 0
    left = C0_CHAIN
    while left < c0_cap:
        n, r, R = inhomogeneous_family(N, n_max)
        while k < len(n) - 1 and left < c0_cap:
            right = 4.0 / (r[k] + r[k + 1])
            if right > left:
                yield left, right, int(n[k]), float(r[k]), float(R[k])
                left = right
            k += 1
        n_max *= 2


def paper_crossings(n_spheres=8, c0_max=C0_CHAIN + 2.0):
    """All sign changes of the paper-variant dE on (2/3, c0_max], exactly (piecewise-linear walk).
    Returns a list of (c0, +1 | -1): +1 where dE turns positive, -1 where it turns <= 0 (at a jump)."""
    N = int(n_spheres)
    out, positive = [], False          # dE(2/3) < 0 since every c_n > 2/3
    for left, right, n, r, R in _paper_pieces(N, c0_max):
        slope = n * r + R - R_HOM * N
        d_left = _linear_delta(n, r, R, left, N)
        if positive and d_left <= 0.0:
            out.append((left, -1))
            positive = False
        if not positive:
            c_k = (n + 1.0 - N) / slope if slope > 0.0 else math.inf
            if c_k < right:
                out.append((max(c_k, left), +1))
                positive = True
    return out


def _critical_paper(N, c0_cap=100.0):
    """First piece on which dE turns positive gives C0c: its zero c_n, or its left end if dE jumps up."""
    for left, right, n, r, R in _paper_pieces(N, c0_cap):
        slope = n * r + R - R_HOM * N
        if slope > 0.0:
            c_k = (n + 1.0 - N) / slope
            if c_k < right:
                return max(c_k, left)
    raise RuntimeError("no critical c0 found below c0_cap")


def _critical_bisect(func, c_start=C0_CHAIN, tol=1e-13):
    """First sign change of func from <= 0 to > 0 above c_start: geometric scan, then bisection."""
    prev = c_start
    for dc in np.geomspace(1e-4, 100.0, 400):
        c = c_start + dc
        if func(c) > 0.0:
            lo, hi = prev, c
            while hi - lo > tol * hi:
                mid = 0.5 * (lo + hi)
                lo, hi = (lo, mid) if func(mid) > 0.0 else (mid, hi)
            return 0.5 * (lo + hi)
        prev = c
    raise RuntimeError("no sign change found")


def critical_c0(n_spheres=8, variant="paper"):
    """C0c = inf{c0 > 2/3 : dE(c0) > 0} for the given variant (see module docstring)."""
    N = int(n_spheres)
    if variant == "optimised":
        return _critical_optimised(N)
    if variant == "paper":
        return _critical_paper(N)
    if variant == "continuum":
        return _critical_bisect(lambda c: delta_energy(c, N, "continuum")["dE"])
    raise ValueError(f"unknown variant {variant!r}; expected one of {VARIANTS}")


# --------------------------------------------------------------------------- driver
def _write_csv(path, header, rows):
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        for row in rows:
            w.writerow([f"{v:.12g}" if isinstance(v, float) else v for v in row])


def run_energetics(params, out_dir: pathlib.Path) -> dict:
    """Fig. 4c: dE(c0 - 2/3) for N spheres and C0c(N).  Writes delta_energy.csv, critical_c0_vs_N.csv,
    delta_energy.png, critical_c0_vs_N.png into out_dir and returns a JSON-serialisable summary."""
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    N, dc0_max, n_points = params.n_spheres, params.dc0_max, params.n_points  # [energetics]
    n_lo, n_hi = params.n_range

    dc0 = np.linspace(0.0, dc0_max, n_points)
    curves = _delta_energy_curves(N, dc0, out_dir / "delta_energy.csv")
    crit = {v: critical_c0(N, v) for v in VARIANTS}
    at_crit = {v: delta_energy(crit[v] * (1 + 1e-12), N, v) for v in VARIANTS}
    Ns = list(range(max(n_lo, 2), n_hi + 1))
    n_series = _critical_c0_series(Ns, out_dir / "critical_c0_vs_N.csv")
    _plot_delta_energy(out_dir / "delta_energy.png", N, dc0, curves, crit, dc0_max)
    _plot_critical_c0(out_dir / "critical_c0_vs_N.png", n_series)

    return {
        "n_spheres": N,
        "units": "kappa = 1, lambda = V/A = 1 (homogeneous sphere radius 3)",
        "sign_convention": "dE = E_hom - E_inh; dE > 0 -> inhomogeneous (small spheres + one large) favoured",
        "critical_c0": crit,
        "critical_dc0": {v: crit[v] - C0_CHAIN for v in VARIANTS},
        "critical_c0_continuum_exact": critical_c0_continuum_exact(N),
        "paper_crossings": [[c, sgn] for c, sgn in paper_crossings(N)],
        "config_at_critical": {v: {k: at_crit[v][k] for k in ("n_small", "r_s", "R_L")} for v in VARIANTS},
        "N_series": n_series,
        "files": ["delta_energy.csv", "critical_c0_vs_N.csv", "delta_energy.png", "critical_c0_vs_N.png"],
    }


def _delta_energy_curves(N, dc0, csv_path):
    """dE of every variant at c0 = 2/3 + dc0 (written with E_inh and the configuration to
    ``csv_path``): {variant: array}."""
    rows, curves = [], {v: np.empty(len(dc0)) for v in VARIANTS}
    for j, d in enumerate(dc0):
        c0 = C0_CHAIN + d
        res = {v: delta_energy(c0, N, v) for v in VARIANTS}
        for v in VARIANTS:
            curves[v][j] = res[v]["dE"]
        row = [float(d), float(c0), res["paper"]["E_hom"]]
        for v in VARIANTS:
            row += [res[v]["dE"], res[v]["E_inh"], res[v]["n_small"], res[v]["r_s"], res[v]["R_L"]]
        rows.append(row)
    header = ["dc0", "c0", "E_hom"]
    for v in VARIANTS:
        header += [f"dE_{v}", f"E_inh_{v}", f"n_{v}", f"r_s_{v}", f"R_L_{v}"]
    _write_csv(csv_path, header, rows)
    return curves


def _critical_c0_series(Ns, csv_path):
    """C0c(N) of every variant and the closed form over ``Ns`` (also written to ``csv_path``):
    the summary's "N_series"."""
    series = {v: [critical_c0(k, v) for k in Ns] for v in VARIANTS}
    exact = [critical_c0_continuum_exact(k) for k in Ns]
    # c0 above which dE_paper > 0 throughout (checked up to 2/3 + 2); differs from C0c by a sawtooth
    paper_last = [(cr[-1][0] if cr and cr[-1][1] > 0 else math.nan)
                  for cr in (paper_crossings(k) for k in Ns)]
    n_opt = [delta_energy(c * (1 + 1e-12), k, "optimised")["n_small"]
             for c, k in zip(series["optimised"], Ns)]
    _write_csv(csv_path,
               ["N", "c0c_paper", "c0c_optimised", "c0c_continuum", "c0c_continuum_exact",
                "dc0c_paper", "dc0c_optimised", "dc0c_continuum", "n_small_optimised_at_c0c",
                "c0_paper_last_crossing"],
               [[k, series["paper"][i], series["optimised"][i], series["continuum"][i], exact[i],
                 series["paper"][i] - C0_CHAIN, series["optimised"][i] - C0_CHAIN,
                 series["continuum"][i] - C0_CHAIN, n_opt[i], paper_last[i]]
                for i, k in enumerate(Ns)])
    return {"N": Ns, **{f"c0c_{v}": series[v] for v in VARIANTS},
            "c0c_continuum_exact": exact, "n_small_optimised": n_opt,
            "c0_paper_last_crossing": paper_last}


_STYLE = {"paper": ("C0", "-", "paper: integer n, $r_s$ closest to $2/\\mathsf{C}_0$"),
          "optimised": ("C1", "--", "optimised: integer n minimising $E_{inh}$"),
          "continuum": ("C2", ":", "continuum: $r_s=2/\\mathsf{C}_0$, real n")}


def _pyplot():
    import matplotlib  # only when drawing: pyplot costs ~0.7 s of start-up
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _plot_delta_energy(path, N, dc0, curves, crit, dc0_max):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for v in VARIANTS:
        col, ls, lab = _STYLE[v]
        ax.plot(dc0, curves[v], color=col, ls=ls, label=lab)
        if crit[v] - C0_CHAIN <= dc0_max:
            ax.axvline(crit[v] - C0_CHAIN, color=col, lw=0.7, ls=ls)
    ax.axhline(0.0, color="k", lw=0.7)
    ax.set_xlabel("$\\mathsf{C}_0 - 2/3$  [$1/\\lambda$]")
    ax.set_ylabel("$\\Delta E = E_{hom} - E_{inh}$  [$\\kappa$]")
    ax.set_title(f"N = {N} spheres, $\\kappa = \\lambda = 1$")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)


def _plot_critical_c0(path, n_series):
    plt = _pyplot()
    Ns = n_series["N"]
    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    for v in VARIANTS:
        col, ls, lab = _STYLE[v]
        ax.loglog(Ns, np.array(n_series[f"c0c_{v}"]) - C0_CHAIN, color=col, ls=ls, marker=".", ms=3,
                  label=lab)
    ax.loglog(Ns, np.array(n_series["c0c_continuum_exact"]) - C0_CHAIN, color="k", lw=0.6,
              label="$(2/3)N^{-1/4}$ (continuum, closed form)")
    ax.set_xlabel("N (spheres in the homogeneous chain)")
    ax.set_ylabel("$\\mathsf{C}_0^{c} - 2/3$  [$1/\\lambda$]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
