r"""Iterative linear solvers for the Newton matrix: GMRES with a block preconditioner.
``solver.linear = "gmres-block"`` (BlockSchurPC): the Schur model freezes f', its only inner
solves are AMG V-cycles on (K + r M)-type operators; converges for dt <~ 10-100 only.
``solver.linear = "gmres-fprime"`` (FPrimeSchurPC, below): the Schur model keeps f'(phi); one
AMG V-cycle and one MUMPS solve with the fourth-order phi block per application; over whole
runs of the small tube a mean of 17-28 GMRES iterations per solve at h = eps ... eps/4 and
dt = 1 ... 1e5; on the default scene 33-45 per dt decade, a few solves of ~200 while the first
pearl forms (results/scaling/).
``solver.linear = "gmres-amg"`` (AMGSchurPC, last): the same model with no factorisation: the
fourth-order block by inner GMRES over two AMG V-cycles on second-order factors; over the whole
small-tube run at h = eps a mean of 25.3 outer iterations per solve (largest 33); at h = eps/2
a mean of 70 (median 35) at dt >= 1e5 near equilibrium (the inexact inner solve),
results/scaling/README.md.

The Newton matrix (rows = test functions, columns = unknowns, fields phi, Phi, mu; P1,
mass-lumped, so M is diagonal; K the stiffness; both carry the 2 pi r weight):

    [ A00  A01  A02 ]   [ -2 D      -2 L    M        ]     L = eps^2 K + M f'(phi)
    [ A10  A11   0  ] = [  2 L      -2 M    0        ]     D = M Phi f''(phi)
    [ A20   0   A22 ]   [ a0 M       0      dt Mob K ]     (+ 2 sigma a'' in A00 with global)

A11 and A02 are diagonal, so Phi and mu eliminate exactly (y1 = A11^-1 (x1 - A10 y0) and
y2 = A02^-1 (x0 - A00 y0 - A01 y1)), leaving the Schur complement for phi

    S = A20 - A22 A02^-1 (A00 - A01 A11^-1 A10) = a0 M + 2 dt Mob K M^-1 (L M^-1 L + D),

a sixth-order operator.  The preconditioner is that elimination done exactly (diagonal scalings
and sparse products with blocks of J itself) with S^-1 replaced by the inverse of

    S_P = a0 M + tau K M^-1 L_c M^-1 L_c,   L_c = eps^2 K + c M,   tau = 2 dt Mob,

i.e. f'(phi) frozen to its bulk value c = 2 (f'(+-1) = 2 -+ 2 eps C0 with the paper's C0) and
D (Phi f'', small) dropped.  With the frozen coefficient S_P is a cubic polynomial in M^-1 K:
M^-1 S_P = p(M^-1 K), p(x) = a0 + tau x (eps^2 x + c)^2, whose roots are real and negative
for tau >= 27 eps^2 / (4 c^3) (dt >= 0.42 here): then, with -r1, -r2, -r3 the roots,

    S_P = tau eps^4 (K + r1 M) M^-1 (K + r2 M) M^-1 (K + r3 M)          (exact factorisation)

and S_P^-1 is three SPD solves with K + r_i M, one AMG V-cycle each (hypre BoomerAMG by
default; options prefix ``blockpc_``, e.g. -blockpc_pc_type gamg).  For smaller tau two roots
are a complex pair z, conj(z); it is replaced by the double real factor (K + |z| M)^2, which
overestimates x^2 + b x + |z|^2 by at most 4/(2 + b/|z|) on x >= 0.  (The brief's cube-root
guess (M + a K) M^-1 (M + a K) M^-1 (M + a K) is the c = 0 case: it misses the
2 dt Mob c^2 K term, the whole operator at low wave numbers when dt is large.)

Where f' is not c (the interface, f' ~ -1 at phi = 0) S_P is only spectrally close to S; GMRES
takes care of the difference.  Dirichlet dofs (reservoir base: phi and mu) are rows and columns
of the identity in J (dolfinx zeroes both), so they split off exactly and the blocks above are
taken on the free dofs only.  Works in parallel (global index sets, parallel AMG).
"""
import numpy as np
from petsc4py import PETSc

# PETSc options of the outer Krylov solve (scene [solver.petsc] and the command line beat them).
# Right preconditioning: GMRES then minimises the true residual, so ksp_rtol is ||J x - F|| / ||F||.
DEFAULT_PETSC = {
    "snes_type": "newtonls",
    "snes_linesearch_type": "bt",
    "ksp_type": "gmres",
    "ksp_pc_side": "right",
    "ksp_rtol": 1e-8,
    "ksp_gmres_restart": 200,
    "ksp_max_it": 400,
}
BULK_FPRIME = 2.0  # f'(+-1) of f = (phi^2 - 1)(phi - eps C0) for eps C0 -> 0
AMG_PREFIX = "blockpc_"
# solver.linear = "gmres-fprime" (FPrimeSchurPC): the same outer solve, FGMRES in case a user
# makes the inner solve of the fourth-order factor a Krylov method (-blockpc_g_ksp_type gmres)
FPRIME_PETSC = {**DEFAULT_PETSC, "ksp_type": "fgmres"}
# c of the f'-Schur model (FPrimeSchurPC): r = 1/(c eps^2), s^2 = c a0 eps^2 / tau.  Measured on
# the small tube with exact factor solves (c = 0.5, 1, 2, 4, 8): 78, 58, 42, 31, 24 GMRES
# iterations at dt = 1e5 and 25, 20, 17, 17, 21 at dt = 1 (results/scaling/README.md).  c grows
# with tau / (a0 eps^4) (fprime_shift): a fixed c = 8 took 60-400 on the default scene's pinching
# state at dt >= 1e4, where c = 32-128 take 36-45 (results/scaling/schur_c_state.txt).
FPRIME_SHIFT = 8.0
SHIFT_POWER = 0.2
SHIFT_OPTION = "blockpc_c"  # -blockpc_c C: a fixed c instead of fprime_shift's
G_PREFIX = "blockpc_g_"   # the fourth-order factor's solver (MUMPS LDL^T unless the options say)
# solver.linear = "gmres-amg" (AMGSchurPC): the G-solve is GMRES to this tolerance, preconditioned by
# two AMG V-cycles on L + sM (options blockpc_l_).  Measured on the small tube's initial state,
# h = 1: 1e-1 / 1e-2 took 34 / 25 outer iterations at dt = 1e5 (results/scaling/README.md)
AMG_INNER_RTOL = 1e-2
AMG_INNER_MAX_IT = 100
L_PREFIX = "blockpc_l_"


class UnsupportedSystem(ValueError):
    pass


def schur_factors(tau, eps, c, a0=1.0):
    """r_i of S_P = tau eps^4 prod_i (K + r_i M) M^-1 ... (see the module docstring), and the
    scale tau eps^4; (None, a0) when tau = 0 (then S_P = a0 M)."""
    if tau <= 0.0:
        return None, a0
    roots = np.roots([tau * eps ** 4, 2 * tau * eps ** 2 * c, tau * c ** 2, a0])
    real = sorted(-z.real for z in roots if abs(z.imag) <= 1e-12 * abs(z))
    pair = [abs(z) for z in roots if abs(z.imag) > 1e-12 * abs(z)]
    r = real + ([pair[0], pair[0]] if pair else [])  # conj pair -> (K + |z| M)^2
    return r, tau * eps ** 4


def fprime_shift(tau, a0, eps):
    """c of the f'-Schur model.  Its error S_F - S = a0 c eps^2 K + tau B / (c eps^2) is small on
    the membrane's soft modes (eps^2 K ~ M there) when c is small and on the bulk's long modes
    (B ~ 4 M, K ~ k^2 M: error / S ~ 1 / (c eps^2 k^2) once tau k^2 >> a0) when c is large, so the
    balance moves to larger c as tau / a0 grows; the power is measured, not derived."""
    return FPRIME_SHIFT * max(1.0, tau / (2.0 * a0 * eps ** 4)) ** SHIFT_POWER


def field_index_sets(model):
    """Global index sets of the owned dofs: (phi free, Phi, mu free, Dirichlet), phi free and
    mu free node by node in the same order (so A02 and A20 are diagonal matrices)."""
    if model.field_names != ["phi", "Phi", "mu"]:
        raise UnsupportedSystem("the block preconditioners (solver.linear = gmres-*) support the "
                                "fields (phi, Phi, mu) only (area_constraint none or global, not local)")
    n_own, start, bc = _owned_dirichlet(model)
    (V0, d0), (_, d1), (V2, d2) = model.sub_maps[:3]
    d0, d1, d2 = (np.asarray(d) for d in (d0, d1, d2))
    # the collapsed phi and mu spaces come from identical sub-elements: dof k is one vertex
    if not (d0.size == d2.size and np.array_equal(d0 < n_own, d2 < n_own)):
        raise UnsupportedSystem("block preconditioner: the phi and mu dofs do not pair up vertex by vertex")
    own = d0 < n_own
    p0, p2 = d0[own], d2[own]
    if not np.array_equal(bc[p0], bc[p2]) or np.any(bc[d1[d1 < n_own]]):
        raise UnsupportedSystem("the block preconditioners need the Dirichlet conditions on phi and "
                                "mu at the same vertices and none on Phi")
    free = ~bc[p0]
    comm = model.mesh.comm

    def gis(local):
        return PETSc.IS().createGeneral((start + local).astype(PETSc.IntType), comm=comm)
    return gis(p0[free]), gis(d1[d1 < n_own]), gis(p2[free]), gis(np.flatnonzero(bc))


def _owned_dirichlet(model):
    """(owned dofs of W on this rank, the first one's global index, mask of the Dirichlet ones)."""
    imap, bs = model.W.dofmap.index_map, model.W.dofmap.index_map_bs
    n_own = imap.size_local * bs
    bc = np.zeros(n_own, dtype=bool)
    for b in model.bcs:
        dofs, first_ghost = b.dof_indices()
        bc[np.asarray(dofs)[:first_ghost]] = True
    return n_own, imap.local_range[0] * bs, bc


class BlockSchurPC:
    """petsc4py python PC context: the exact block elimination of Phi and mu with the Schur
    complement of phi approximated by S_P (module docstring)."""

    def __init__(self, model, c=BULK_FPRIME):
        self.model, self.c = model, c
        self.sets = field_index_sets(model)
        self.blocks = None   # the sub-matrices of J, reused between set-ups
        self.factors = []    # [[K + r_i M, its AMG KSP], ...], rebuilt in place at each set-up
        self.work, self.y0 = None, None  # work vectors, made at the first application
        self.setups = 0
        self.applies = 0

    # -- set-up: whenever J changed ----------------------------------------------------
    def setUp(self, pc):
        a0, dt_mob = self._extract_blocks(pc)
        self.r, self.scale = schur_factors(2.0 * dt_mob, self.model.eps, self.c, a0)
        if self.r is not None:
            self._build_factors(self.blocks["A22"], 1.0 / dt_mob, (pc.getOptionsPrefix() or "") + AMG_PREFIX)
        self.setups += 1

    def _extract_blocks(self, pc):
        """The blocks of J (reusing last set-up's matrices) and the diagonals; returns (a0, dt Mob)."""
        _, P = pc.getOperators()
        i0, i1, i2, _ = self.sets
        names = [("A00", i0, i0), ("A01", i0, i1), ("A02", i0, i2), ("A10", i1, i0),
                 ("A11", i1, i1), ("A20", i2, i0), ("A22", i2, i2)]
        old = self.blocks or {}
        self.blocks = {k: P.createSubMatrix(r, c, submat=old.get(k)) for k, r, c in names}
        if self.setups == 0:  # the structure the elimination relies on (checked once)
            self._check_structure(P)
        self.d11 = self.blocks["A11"].getDiagonal()  # -2 M (all vertices)
        self.m02 = self.blocks["A02"].getDiagonal()  # M (free vertices), the pivot of the mu elimination
        m = self.model
        a0 = float(m.bdf[0].value) if m.bdf is not None else 1.0
        return a0, float(m.dt.value) * float(m.mobility.value)

    def _check_structure(self, P):
        i0, i1, i2, _ = self.sets
        B = self.blocks
        for name in ("A11", "A02", "A20"):
            off = B[name].copy()
            off.setDiagonal(off.getDiagonal() * 0.0)
            if off.norm() > 1e-12 * max(B[name].norm(), 1e-300):
                raise UnsupportedSystem(f"block preconditioner: block {name} is not diagonal "
                                        "(needs P1 with mass lumping: model.degree = 1)")
            off.destroy()
        for r, c in ((i1, i2), (i2, i1)):
            Z = P.createSubMatrix(r, c)
            if Z.norm() > 0.0:
                raise UnsupportedSystem("block preconditioner: the Phi-mu coupling is not zero")
            Z.destroy()

    def _build_factors(self, A22, k_scale, prefix):
        """F_i = K + r_i M with K = A22 / (dt Mob), each with an AMG preconditioner whose options
        are under ``prefix`` (the owning solver's + blockpc_)."""
        while len(self.factors) < len(self.r):
            self.factors.append([None, _amg_ksp(A22.getComm(), prefix)])
        for f, r in zip(self.factors, self.r):
            if f[0] is None:
                f[0] = A22.copy()
            else:
                A22.copy(f[0], structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
            f[0].scale(k_scale)
            f[0].setDiagonal(self.m02 * r, addv=PETSc.InsertMode.ADD_VALUES)
            f[1].setOperators(f[0])
            f[1].setUp()

    # -- application: y = P^-1 x -----------------------------------------------------------
    def apply(self, pc, x, y):
        B = self.blocks
        xs = [x.getSubVector(s) for s in self.sets]
        x0, x1, x2, xb = xs
        if self.work is None:
            self.work = {k: v.duplicate() for k, v in
                         (("t1", x1), ("b0", x0), ("rhs", x2), ("y1", x1), ("y2", x0), ("w0", x0),
                          ("w1", x1))}
        t1, b0, rhs, y1, y2, w0, w1 = (self.work[k] for k in ("t1", "b0", "rhs", "y1", "y2", "w0", "w1"))
        # right-hand side of the Schur system: x2 - A22 A02^-1 (x0 - A01 A11^-1 x1)
        t1.pointwiseDivide(x1, self.d11)
        B["A01"].mult(t1, b0)
        b0.aypx(-1.0, x0)                              # b0 = x0 - A01 A11^-1 x1
        w0.pointwiseDivide(b0, self.m02)
        B["A22"].mult(w0, rhs)
        rhs.aypx(-1.0, x2)
        y0 = self.schur_solve(rhs)
        # back-substitution with the rows of J themselves
        B["A10"].mult(y0, w1)
        y1.waxpy(-1.0, w1, x1)
        y1.pointwiseDivide(y1, self.d11)               # y1 = A11^-1 (x1 - A10 y0)
        B["A00"].mult(y0, y2)
        B["A01"].multAdd(y1, y2, y2)
        y2.aypx(-1.0, x0)
        y2.pointwiseDivide(y2, self.m02)               # y2 = A02^-1 (x0 - A00 y0 - A01 y1)
        for s, part in zip(self.sets, (y0, y1, y2, xb)):
            ys = y.getSubVector(s)
            part.copy(ys)
            y.restoreSubVector(s, ys)
        for s, sub in zip(self.sets, xs):
            x.restoreSubVector(s, sub)
        self.applies += 1

    def schur_solve(self, rhs):
        """S_P^-1 rhs = (1/scale) F3^-1 M F2^-1 M F1^-1 rhs (one V-cycle per factor)."""
        if self.y0 is None:
            self.y0, self.v0 = rhs.duplicate(), rhs.duplicate()
        y, v = self.y0, self.v0
        if self.r is None:  # dt = 0: S = a0 M exactly
            y.pointwiseDivide(rhs, self.m02)
        else:
            rhs.copy(v)
            for k, (F, ksp) in enumerate(self.factors):
                if k:
                    v.pointwiseMult(y, self.m02)
                ksp.solve(v, y)
        y.scale(1.0 / self.scale)
        return y

    def view(self, pc, viewer):
        viewer.printfASCII(f"block Schur PC (phi | Phi, mu eliminated), c = {self.c}, "
                           f"S_P factors r = {self.r}, scale = {self.scale}\n")


class FPrimeSchurPC(BlockSchurPC):
    r"""The same elimination with a Schur model that keeps f'(phi) and D, rebuilt with J.

    With B = L M^-1 L + D (the fourth-order block, taken from J: B = -(A00 - A01 A11^-1 A10) / 2),
    S = a0 M + tau K M^-1 B, and the model is the two-factor product

        S_F = tau (K + r M) M^-1 (B + s^2 M),   r = 1 / (c eps^2),   s^2 = c a0 eps^2 / tau,

    (the cross terms of (L + i s M) M^-1 (L - i s M) cancel: no commuting assumption), so with
    tau r s^2 = a0 the a0 M of S becomes a0 (c eps^2 K + B / (c eps^2)): of the size of a0 M on
    the bulk's smooth modes (B ~ f'^2 M = 4 M) and on the membrane's soft modes (B ~ 0 there, but
    eps^2 K ~ M across the interface), and small against tau K M^-1 B on the rest.  The frozen
    S_P has no B, so it cannot be small on the soft modes (L ~ 0 there, f' ~ -1); S_F is,
    because B keeps f'(phi) and D exactly.

    S_F^-1 = (1/tau) (B + s^2 M)^-1 M (K + r M)^-1: one AMG V-cycle on the SPD K + r M (options
    ``blockpc_``) and a solve with B + s^2 M (options ``blockpc_g_``; MUMPS LDL^T by default: AMG
    on this fourth-order operator with the membrane's near-null space needs 50-300 inner
    iterations at dt >= 1e4, results/scaling/README.md).
    """

    def __init__(self, model, c=None):
        super().__init__(model, c=c)
        self.fixed_c, self.G = c, None  # None: fprime_shift's c, unless -blockpc_c says

    def setUp(self, pc):
        a0, dt_mob = self._extract_blocks(pc)
        self.tau = 2.0 * dt_mob
        self.r, self.scale = None, a0  # dt = 0: S = a0 M exactly (schur_solve)
        if self.tau > 0.0:
            eps, prefix = self.model.eps, pc.getOptionsPrefix() or ""
            options, fixed = PETSc.Options(prefix), self.fixed_c
            if options.hasName(SHIFT_OPTION):
                fixed = options.getReal(SHIFT_OPTION)
            self.c = fixed if fixed is not None else fprime_shift(self.tau, a0, eps)
            self.r, self.scale = [1.0 / (self.c * eps ** 2)], self.tau
            self._build_factors(self.blocks["A22"], 1.0 / dt_mob, prefix + AMG_PREFIX)
            self._build_g(self.c * a0 * eps ** 2 / self.tau, prefix + G_PREFIX)
        self.setups += 1

    def _build_g(self, s2, prefix):
        """G = B + s^2 M = (A01 A11^-1 A10 - A00) / 2 + s^2 M, and its solver."""
        B = self.blocks
        inv11 = self.d11.copy()
        inv11.reciprocal()
        T = B["A10"].copy()
        T.diagonalScale(L=inv11)
        G = B["A01"].matMult(T)
        G.axpy(-1.0, B["A00"], structure=PETSc.Mat.Structure.DIFFERENT_NONZERO_PATTERN)
        G.scale(0.5)
        G.setDiagonal(self.m02 * s2, addv=PETSc.InsertMode.ADD_VALUES)
        T.destroy()
        G.setOption(PETSc.Mat.Option.SYMMETRIC, True)  # L M^-1 L, D and sigma a'' all are
        if self.G is None:
            self.G, self.g_ksp, self.g_its = G, self._new_g_ksp(G.getComm(), prefix), 0
        else:  # into the same matrix: MUMPS keeps its symbolic factorisation
            self.G.zeroEntries()
            self.G.axpy(1.0, G, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
            G.destroy()
        self.g_ksp.setOperators(self.G)
        self.g_ksp.setUp()

    def _new_g_ksp(self, comm, prefix):
        ksp = PETSc.KSP().create(comm)
        ksp.setOptionsPrefix(prefix)
        ksp.setType("preonly")
        ksp.getPC().setType("cholesky")  # MUMPS LDL^T: G may be indefinite (D)
        ksp.getPC().setFactorSolverType("mumps")
        ksp.setFromOptions()
        return ksp

    def schur_solve(self, rhs):
        """S_F^-1 rhs = (1/tau) G^-1 M (K + r M)^-1 rhs."""
        if self.y0 is None:
            self.y0, self.v0 = rhs.duplicate(), rhs.duplicate()
        y, v = self.y0, self.v0
        if self.r is None:
            y.pointwiseDivide(rhs, self.m02)
        else:
            self.factors[0][1].solve(rhs, v)
            v.pointwiseMult(v, self.m02)
            self.g_ksp.solve(v, y)
            self.g_its += self.g_ksp.getIterationNumber()
        y.scale(1.0 / self.scale)
        return y

    def view(self, pc, viewer):
        viewer.printfASCII(f"f'-Schur block PC (phi | Phi, mu eliminated), c = {self.c}, "
                           f"tau = {self.tau}\n")


class AMGSchurPC(FPrimeSchurPC):
    r"""FPrimeSchurPC with AMG only: the solve with the fourth-order G = L M^-1 L + D + s^2 M is
    GMRES to AMG_INNER_RTOL (options ``blockpc_g_``) on G itself (a sparse product of J's
    blocks), right-preconditioned by its split into two second-order factors

        G_A = (L + s M) M^-1 (L + s M),   L = A10 / 2 on the free vertices (from J),

    each applied by one BoomerAMG V-cycle (options ``blockpc_l_``).  G_A - G = 2 s L - D: on an
    eigenmode of M^-1 L with eigenvalue l >= 0, (l + s)^2 / (l^2 + s^2) is in [1, 2] for every s,
    so the membrane's soft modes (l ~ 0) keep their small eigenvalue s^2.  G_A misses D = M Phi
    f''(phi) and L's few negative modes (l ~ -0.04 on the small tube); G_A alone in place of G
    fails at dt >= 1e4 (also with exact factor solves), because S's small eigenvalues at large
    dt are those of B = L M^-1 L + D, so the inner GMRES puts G back (results/scaling/README.md).
    The outer solve is FGMRES (FPRIME_PETSC): the inner GMRES is not a fixed linear map."""

    def __init__(self, model, c=None):
        super().__init__(model, c=c)
        self.l_mat, self.l_ksp = None, None
        self.i_phi_rows = phi_rows_at_free_vertices(model)

    def _extract_blocks(self, pc):
        _, P = pc.getOperators()
        self.l_mat = P.createSubMatrix(self.i_phi_rows, self.sets[0], submat=self.l_mat)
        return super()._extract_blocks(pc)

    def _build_g(self, s2, prefix):
        """L + s M on the free vertices with its AMG, then G and its inner GMRES."""
        self.l_mat.scale(0.5)
        self.l_mat.setDiagonal(self.m02 * np.sqrt(s2), addv=PETSc.InsertMode.ADD_VALUES)
        if self.l_ksp is None:
            self.l_ksp = _amg_ksp(self.l_mat.getComm(), prefix[:-len(G_PREFIX)] + L_PREFIX)
        self.l_ksp.setOperators(self.l_mat)
        self.l_ksp.setUp()
        super()._build_g(s2, prefix)

    def _new_g_ksp(self, comm, prefix):
        ksp = PETSc.KSP().create(comm)
        ksp.setOptionsPrefix(prefix)
        ksp.setType("gmres")
        ksp.setPCSide(PETSc.PC.Side.RIGHT)
        ksp.setTolerances(rtol=AMG_INNER_RTOL, max_it=AMG_INNER_MAX_IT)
        ksp.getPC().setType("python")
        ksp.getPC().setPythonContext(_SplitG(self))
        ksp.setFromOptions()
        return ksp

    def view(self, pc, viewer):
        viewer.printfASCII(f"AMG f'-Schur block PC (phi | Phi, mu eliminated), c = {self.c}, "
                           f"tau = {self.tau}, G by GMRES with (L + sM) M^-1 (L + sM)\n")


class _SplitG:
    """python PC context of the inner solve: y = G_A^-1 x = (L + sM)^-1 M (L + sM)^-1 x."""

    def __init__(self, owner):
        self.owner, self.work = owner, None

    def apply(self, pc, x, y):
        o = self.owner
        if self.work is None:
            self.work = x.duplicate()
        o.l_ksp.solve(x, self.work)
        self.work.pointwiseMult(self.work, o.m02)
        o.l_ksp.solve(self.work, y)


def _amg_ksp(comm, prefix):
    """One BoomerAMG V-cycle (KSP preonly), options under ``prefix``."""
    ksp = PETSc.KSP().create(comm)
    ksp.setOptionsPrefix(prefix)
    ksp.setType("preonly")
    ksp.getPC().setType("hypre")
    ksp.getPC().setHYPREType("boomeramg")
    ksp.setFromOptions()
    return ksp


def phi_rows_at_free_vertices(model):
    """Global index set of the owned Phi dofs at the free vertices, in the order of the phi free
    set of field_index_sets (the collapsed sub-spaces share one vertex layout)."""
    n_own, start, bc = _owned_dirichlet(model)
    d0, d1 = (np.asarray(model.sub_maps[i][1]) for i in (0, 1))
    own = d0 < n_own
    rows = d1[own][~bc[d0[own]]]
    return PETSc.IS().createGeneral((start + rows).astype(PETSc.IntType), comm=model.mesh.comm)


PRECONDITIONERS = {"gmres-block": BlockSchurPC, "gmres-fprime": FPrimeSchurPC, "gmres-amg": AMGSchurPC}
PETSC_DEFAULTS = {"gmres-block": DEFAULT_PETSC, "gmres-fprime": FPRIME_PETSC, "gmres-amg": FPRIME_PETSC}


def attach(ksp, model, linear="gmres-block"):
    """Make ``ksp``'s preconditioner the block PC ``linear`` of ``model``; returns the context."""
    ctx = PRECONDITIONERS[linear](model)
    pc = ksp.getPC()
    pc.setType("python")
    pc.setPythonContext(ctx)
    return ctx
