"""Geometric multigrid for the coupled (v, g) Jacobian: PCMG with Galerkin coarse operators.

``-pc_type python -pc_python_type ngfpetsc.multigrid.GalerkinMG`` (preset ``mg``). The
preconditioner applied to a Jacobian J is one V-cycle of PCMG on the row-scaled matrix
D J, D = diag(1 / max_j |J_ij|)::

    M^-1 r = MG(D J)^-1 (D r)

* Row scaling: the fluidity rows scale with g, which spans twenty decades across a deep layer;
  unscaled, ILU meets zero pivots and the Galerkin products weigh the tail rows by 1e-20.
* Interpolation: linear, tensor product kron(P_z, P_x) acting on both fields of a point alike
  (the DMDA's interleaved (v, g) ordering), built here because PETSc's DMDA coarsening needs
  an even number of intervals in every direction (140 cell-centred rows: 139 intervals).
  Every other node is kept; the first and last node of each direction are always kept, so the
  walls, the symmetry column, the surface row and the floor row are coarse nodes.
* Coarse operators: Galerkin, P^T (D J) P (``-pc_mg_galerkin both`` of the inner PCMG), so the
  coefficient P/g and the v-g coupling through mu = |grad v| / g survive coarsening.
* Smoother: one Richardson sweep of ILU(0) (block Jacobi + ILU(0) across ranks) before and
  after the coarse correction: the v-g coupling is local to a point, which ILU on the
  interleaved ordering resolves on every level. MUMPS LU on the coarsest level, factorised
  whole on every rank (:class:`ReplicatedLU`): parallel MUMPS schedules its work dynamically,
  and the same run on 4 ranks took 33, 34 or 89 Newton steps from one run to the next.

The inner PCMG has the options prefix of this PC followed by ``gmg_``: every PCMG option is
reachable, e.g. ``-gmg_mg_levels_ksp_max_it 2`` or ``-gmg_pc_mg_cycle_type w``. Own options
(under this PC's prefix):

* ``-pc_gmg_coarse_points <1500>``: coarsen until a level has at most this many points (a grid
  no larger than that is factorised by the coarse solver alone).
* ``-pc_gmg_residual_check <0>``: the Krylov stop's check (:class:`ScaledResidualCheck`,
  installed by the solver on a left-preconditioned KSP): a solve that the preconditioned norm
  calls converged goes on while its row-scaled true residual is above this fraction of its
  start and still falling; 0: off (the default, see the class), 0.5 in the PTC phases of a
  deep-tail cold start (:data:`DEEP_TAIL_RESIDUAL_CHECK`).

The solver itself runs the ``lu`` preset instead of this one on grids of at most
``-pc_gmg_direct_points`` (default 5000) points (:func:`factorise_instead`).

The grid is the DMDA on the SNES (``ngfpetsc.newton`` gives it one on the semismooth path), which
reaches this PC through its KSP. Needs the semismooth wall rows: SNESVI's reduced-space matrices
are not on the grid (and under SNESVI the SNES has no DM).
"""
from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp
from petsc4py import PETSc

from .presets import MUMPS_ORDERING

COARSE_POINTS = 1500
RESIDUAL_CHECK = 0.0
"""Default of ``-pc_gmg_residual_check`` (:class:`ScaledResidualCheck`): off, but in the PTC
phases of a deep-tail cold start (:data:`DEEP_TAIL_RESIDUAL_CHECK`)."""
DEEP_TAIL_RESIDUAL_CHECK = 0.5
"""``-pc_gmg_residual_check`` in the PTC phases of a cold start under
``pseudo_transient.DEEP_TAIL_RULE`` (``newton.Run.deep_tail``; the options given win): there
the floored tail's rows gave the ILU(0) smoother the pivot behind a false Krylov stop (W = 142,
H = 140, 23.7 deg on 3 ranks: 21 Newton steps without the check, 20 with it), and no warm start runs
there (the check made one fail: :class:`ScaledResidualCheck`)."""
DIRECT_POINTS = 5000
"""Grids of at most this many points are solved with the lu preset (:func:`factorise_instead`)."""

LEVEL_DEFAULTS = {
    "pc_mg_galerkin": "both",
    "mg_levels_ksp_type": "richardson",
    "mg_levels_ksp_max_it": 1,
    "mg_levels_pc_type": "bjacobi",
    "mg_levels_sub_pc_type": "ilu",
    "mg_coarse_ksp_type": "preonly",
    "mg_coarse_pc_type": "python",
    "mg_coarse_pc_python_type": "ngfpetsc.multigrid.ReplicatedLU",
}
REPLICATED_PREFIX = "replicated_"
"""Options prefix of :class:`ReplicatedLU`'s sequential factorisation, after its own PC's."""
COARSE_FACTOR_PREFIX = "mg_coarse_" + REPLICATED_PREFIX
"""Options prefix (under the multigrid's ``gmg_``) of the coarsest level's factorisation, e.g.
``-gmg_mg_coarse_replicated_mat_mumps_icntl_14 100``."""
LEVEL_DEFAULTS.update({COARSE_FACTOR_PREFIX + "pc_type": "lu",
                       COARSE_FACTOR_PREFIX + "pc_factor_mat_solver_type": "mumps",
                       COARSE_FACTOR_PREFIX + "mat_mumps_icntl_7": MUMPS_ORDERING})


def coarse_subset(n: int) -> np.ndarray:
    """Indices of the nodes of a line of n nodes kept on the next coarser level: every other
    node, and always the last one.

    >>> coarse_subset(5).tolist(), coarse_subset(6).tolist()
    ([0, 2, 4], [0, 2, 4, 5])
    """
    keep = np.arange(0, n, 2)
    return keep if keep[-1] == n - 1 else np.append(keep, n - 1)


def interpolation_1d(coords: np.ndarray, keep: np.ndarray):
    """Linear interpolation from the kept nodes of a line of nodes at ``coords``.

    Returns (left, right, w): fine node k = (1 - w_k) coarse[left_k] + w_k coarse[right_k], with
    coarse indices into ``keep``. The coordinates matter below the finest level, where the
    last interval of a line can be shorter than the others.

    >>> l, r, w = interpolation_1d(np.arange(6.0), coarse_subset(6))
    >>> l.tolist(), r.tolist(), w.tolist()
    ([0, 0, 1, 1, 2, 2], [1, 1, 2, 2, 3, 3], [0.0, 0.5, 0.0, 0.5, 0.0, 1.0])
    >>> interpolation_1d(np.array([0.0, 2.0, 4.0, 5.0]), np.array([0, 2, 3]))[2].tolist()
    [0.0, 0.5, 0.0, 1.0]
    """
    n = len(coords)
    left = np.clip(np.searchsorted(keep, np.arange(n), side="right") - 1, 0, len(keep) - 2)
    right = left + 1
    xl, xr = coords[keep[left]], coords[keep[right]]
    return left, right, (coords - xl) / (xr - xl)


def dmda_numbering(sizes_x, sizes_y) -> np.ndarray:
    """PETSc's global point numbering of a 2-D DMDA-like layout: array (ny, nx) of indices.

    Rank (rx, ry) = rx + px ry owns columns sizes_x[rx] and rows sizes_y[ry], numbered row by
    row after all lower ranks.

    >>> dmda_numbering([2, 1], [1, 1]).tolist()
    [[0, 1, 2], [3, 4, 5]]
    >>> dmda_numbering([1, 1], [2]).tolist()
    [[0, 2], [1, 3]]
    """
    sx, sy = np.asarray(sizes_x), np.asarray(sizes_y)
    x0, y0 = np.concatenate([[0], np.cumsum(sx)]), np.concatenate([[0], np.cumsum(sy)])
    owned = np.outer(sy, sx).ravel()                      # points per rank, rank = rx + px ry
    offset = np.concatenate([[0], np.cumsum(owned)])[:-1].reshape(len(sy), len(sx))
    rx = np.repeat(np.arange(len(sx)), sx)                # rank column of every x node
    ry = np.repeat(np.arange(len(sy)), sy)
    i, j = np.arange(x0[-1]), np.arange(y0[-1])
    local = (j - y0[ry])[:, None] * sx[rx][None, :] + (i - x0[rx])[None, :]
    return offset[ry[:, None], rx[None, :]] + local


class Level:
    """One grid level: its node coordinates per direction (in finest-grid node spacings) and
    how its points are distributed over the ranks."""

    def __init__(self, sizes_x, sizes_y, rank_x: int, rank_y: int, x=None, y=None):
        self.sizes_x, self.sizes_y = np.asarray(sizes_x), np.asarray(sizes_y)
        self.rank_x, self.rank_y = rank_x, rank_y
        self.numbering = dmda_numbering(sizes_x, sizes_y)
        self.nx, self.ny = int(self.sizes_x.sum()), int(self.sizes_y.sum())
        self.x = np.arange(float(self.nx)) if x is None else x
        self.y = np.arange(float(self.ny)) if y is None else y

    @property
    def points(self) -> int:
        return self.nx * self.ny

    def owned(self):
        """(first, end) of this rank's columns and rows."""
        x0, y0 = np.concatenate([[0], np.cumsum(self.sizes_x)]), \
            np.concatenate([[0], np.cumsum(self.sizes_y)])
        return (x0[self.rank_x], x0[self.rank_x + 1]), (y0[self.rank_y], y0[self.rank_y + 1])

    def coarsen(self):
        """The next coarser level (nodes kept by :func:`coarse_subset`, each on the rank that
        owns it here) and the index arrays of the kept columns and rows."""
        kx, ky = coarse_subset(self.nx), coarse_subset(self.ny)
        bx = np.concatenate([[0], np.cumsum(self.sizes_x)])
        by = np.concatenate([[0], np.cumsum(self.sizes_y)])
        cx = np.histogram(kx, bins=bx)[0]
        cy = np.histogram(ky, bins=by)[0]
        return Level(cx, cy, self.rank_x, self.rank_y, self.x[kx], self.y[ky]), kx, ky


def prolongation(fine: Level, coarse: Level, kx, ky, comm, dof: int = 2) -> PETSc.Mat:
    """The interpolation matrix from ``coarse`` to ``fine`` (rows: this rank's fine points in
    PETSc ordering, ``dof`` unknowns each, interleaved)."""
    lx, rx, wx = interpolation_1d(fine.x, kx)
    lz, rz, wz = interpolation_1d(fine.y, ky)
    (xs, xe), (ys, ye) = fine.owned()
    i, j = np.arange(xs, xe), np.arange(ys, ye)
    cols, vals = [], []
    for cz, wgt_z in ((lz[j], 1.0 - wz[j]), (rz[j], wz[j])):
        for cx_, wgt_x in ((lx[i], 1.0 - wx[i]), (rx[i], wx[i])):
            cols.append(coarse.numbering[cz[:, None], cx_[None, :]].ravel())
            vals.append(np.outer(wgt_z, wgt_x).ravel())
    npts = (xe - xs) * (ye - ys)
    rows = np.tile(np.arange(npts), 4)
    cols, vals = np.concatenate(cols), np.concatenate(vals)
    keep = vals != 0.0
    pts = sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(npts, coarse.points))
    P = sp.kron(pts, sp.identity(dof), format="csr")
    P.sort_indices()
    (cxs, cxe), (cys, cye) = coarse.owned()
    n_coarse = (cxe - cxs) * (cye - cys) * dof
    M = PETSc.Mat().createAIJ(size=((npts * dof, fine.points * dof),
                                    (n_coarse, coarse.points * dof)),
                              csr=(P.indptr.astype(PETSc.IntType),
                                   P.indices.astype(PETSc.IntType), P.data), comm=comm)
    M.assemble()
    return M


def hierarchy(da: PETSc.DMDA, coarse_points: int = COARSE_POINTS):
    """Interpolation matrices of the grid of ``da``, coarsest first."""
    comm = da.getComm()
    lx, ly = da.getOwnershipRanges()[:2]
    px = len(lx)
    rank = comm.getRank()
    level = Level(lx, ly, rank % px, rank // px)
    mats = []
    while level.points > coarse_points and min(level.nx, level.ny) > 3:
        coarse, kx, ky = level.coarsen()
        mats.append(prolongation(level, coarse, kx, ky, comm, dof=da.getDof()))
        level = coarse
    return mats[::-1]


def row_scale(A: PETSc.Mat, d: PETSc.Vec) -> None:
    """d_i = 1 / max_j |A_ij| (1 for an empty row)."""
    ai, aj, av = A.getValuesCSR()
    del aj
    big = np.zeros(len(ai) - 1)
    nonempty = np.diff(ai) > 0
    big[nonempty] = np.maximum.reduceat(np.abs(av, out=av), ai[:-1][nonempty])
    big[big == 0.0] = 1.0
    d.getArray()[:] = 1.0 / big


class ReplicatedLU:
    """petsc4py Python-PC context: the LU solve of a small parallel matrix, factorised whole on
    every rank (PCREDUNDANT's idea, with the factor reachable from Python: ``self.lu``).

    Each set-up gathers the matrix onto every rank (``Mat.getRedundantMatrix``) and factorises
    it there with a sequential PC (type and package from the options under this PC's prefix
    followed by ``REPLICATED_PREFIX``; the multigrid's defaults give MUMPS); each application
    gathers the right-hand side, solves, and keeps the owned part. A sequential factorisation
    is the same from run to run, where parallel MUMPS is not (its dynamic scheduling); on one
    rank the matrix is factorised as it is, without a copy. Later set-ups refill the gathered
    copy in place: the operator's nonzero pattern must not change (the multigrid's Galerkin
    products keep theirs)."""

    def __init__(self):
        self.lu = self.copy = self.scatter = self.b = self.x = None

    def setUp(self, pc):
        _, A = pc.getOperators()
        size = A.getComm().getSize()
        if size > 1:
            self.copy = A.getRedundantMatrix(size, out=self.copy)
        operator = self.copy if size > 1 else A
        if self.lu is None:
            if size > 1 and self.scatter is None:    # (before the PC: a failed set-up
                # below leaves no PC without its scatter, and a retry makes no second one)
                self.scatter, self.b = PETSc.Scatter.toAll(A.createVecRight())
                self.x = self.b.duplicate()
            lu = PETSc.PC().create(comm=PETSc.COMM_SELF)
            lu.setOptionsPrefix((pc.getOptionsPrefix() or "") + REPLICATED_PREFIX)
            lu.setOperators(operator, operator)
            lu.setFromOptions()
            self.lu = lu
        else:
            self.lu.setOperators(operator, operator)
        self.lu.setUp()

    def apply(self, pc, x, y):
        if self.scatter is None:
            self.lu.apply(x, y)
            return
        self.scatter.scatter(x, self.b, addv=PETSc.InsertMode.INSERT_VALUES,
                             mode=PETSc.ScatterMode.FORWARD)
        self.lu.apply(self.b, self.x)
        start, end = y.getOwnershipRange()
        y.getArray()[:] = self.x.getArray(readonly=True)[start:end]

    def view(self, pc, viewer):
        viewer.printfASCII("  LU of the whole matrix on every rank\n")
        if self.lu is not None:
            self.lu.view(viewer)

    def destroy(self, pc):
        for obj in (self.lu, self.copy, self.scatter, self.b, self.x):
            if obj is not None:
                obj.destroy()


class GalerkinMG:
    """petsc4py Python-PC context: one V-cycle of Galerkin PCMG on the row-scaled operator."""

    def __init__(self):
        self.da = None
        self.inner = None
        self.As = None
        self.direct = False      # the grid is no larger than a coarsest level: LU alone
        self.d = self.work = None
        self.mats = []

    def setFromOptions(self, pc):
        opts = PETSc.Options(pc.getOptionsPrefix())
        self.coarse_points = opts.getInt("pc_gmg_coarse_points", COARSE_POINTS)

    def setUp(self, pc):
        if self.da is None:
            self.da = pc.getDM()
        if self.da is None or self.da.getType() != PETSc.DM.Type.DA:
            raise RuntimeError("ngfpetsc.multigrid.GalerkinMG needs the DMDA on the SNES (only "
                               "the semismooth wall rows give the SNES one); use an LU preset")
        if not hasattr(self, "coarse_points"):
            self.setFromOptions(pc)
        _, A = pc.getOperators()
        if A.getSize()[0] != self.da.getDof() * np.prod(self.da.getSizes()):
            raise RuntimeError("ngfpetsc.multigrid.GalerkinMG: the operator is not on the grid "
                               "(SNESVI's reduced space?); use solver.complementarity = "
                               "'semismooth' or an LU preset")
        if self.inner is None:
            self.mats = hierarchy(self.da, self.coarse_points)   # none on a small grid
            self.direct = not self.mats
        if self.direct:        # LU needs no row scaling (it pivots): factor A itself
            operator = A
        else:
            if self.As is None:
                # shares A's structure, which never changes after the first set-up (the
                # pattern matrix refuses new nonzeros; the DMDA's box is preallocated whole)
                self.As = A.duplicate(copy=PETSc.Mat.DuplicateOption.SHARE_NONZERO_PATTERN)
                self.d, self.work = A.createVecLeft(), A.createVecLeft()
            A.copy(self.As, structure=PETSc.Mat.Structure.SAME_NONZERO_PATTERN)
            row_scale(A, self.d)
            self.As.diagonalScale(L=self.d)
            operator = self.As
        if self.inner is None:
            self.inner = self._build(pc, operator)
        else:
            self.inner.setOperators(operator, operator)
            self.inner.setUp()

    def _build(self, pc, operator: PETSc.Mat) -> PETSc.PC:
        prefix = (pc.getOptionsPrefix() or "") + "gmg_"
        opts = PETSc.Options()
        inserted = [k for k in LEVEL_DEFAULTS if not opts.hasName(prefix + k)]
        for key in inserted:
            opts.setValue(prefix + key, str(LEVEL_DEFAULTS[key]))
        mats = self.mats
        inner = PETSc.PC().create(comm=pc.getComm())
        if mats:
            inner.setOptionsPrefix(prefix)
            inner.setType(PETSc.PC.Type.MG)
            inner.setMGLevels(len(mats) + 1)
            for level, P in enumerate(mats, start=1):
                inner.setMGInterpolation(level, P)
        else:   # a grid no larger than a coarsest level: its coarse solve alone (the
            # coarse level's PC from LEVEL_DEFAULTS: ReplicatedLU)
            inner.setOptionsPrefix(prefix + "mg_coarse_")
        inner.setOperators(operator, operator)
        try:
            inner.setFromOptions()
            inner.setUp()   # the level solvers read their options here
        finally:            # (also after a failed set-up: no default left in the database)
            for key in inserted:
                opts.delValue(prefix + key)
        self.levels = len(mats) + 1
        return inner

    def apply(self, pc, x, y):
        if self.direct:
            self.inner.apply(x, y)
            return
        self.work.pointwiseMult(x, self.d)
        self.inner.apply(self.work, y)

    def view(self, pc, viewer):
        viewer.printfASCII("  LU (a grid no larger than a coarsest level)\n" if self.direct else
                           f"  Galerkin PCMG on the row-scaled operator, {self.levels} levels\n")
        if self.inner is not None:
            self.inner.view(viewer)

    def destroy(self, pc):
        for obj in (self.inner, self.As, self.work, self.d):
            if obj is not None:
                obj.destroy()


class ScaledResidualCheck:
    """KSP convergence test of a left-preconditioned Krylov solve with :class:`GalerkinMG` from
    a zero initial guess (the SNES's): PETSc's default test on the preconditioned residual norm
    (rtol, atol, dtol, NaN; not its options for other initial norms), with one check before it
    stops.

    Left-preconditioned GMRES measures ||M^-1 (b - A x)||, and an ILU(0) smoother with a small
    pivot (the row-scaled cold start of W = 142, H = 140, 1 d, the 9th PTC step: on 3 ranks
    ||M^-1 b|| was 3.9e7 against 4e2 to 8e2 at the steps around it, on one rank 2.3e4) makes
    that norm one spike: one iteration removes it, the test reports CONVERGED_RTOL, and the
    true residual has not moved (||r|| / ||b|| = 1.000003; the Newton step was a null step).
    So where the default test would stop, the row-scaled true residual ||D (b - A x)|| (D the
    preconditioner's row scaling, ``GalerkinMG.d``) is computed (``KSPBuildResidual``: one
    product more), and the solve goes on while it exceeds ``bound`` times ||D b|| and fell by
    more than 10 % since the last check (so a solve that cannot get there stops, as it would
    have). With 0.5 the W = 142, 23.7 deg cold level took 20 instead of 21 steps on 3 ranks
    and the robustness matrix's cases the same steps or fewer, but the warm start of W = 142,
    1 d from 30 to 29.5 deg failed its PTC (100 Newton steps with the cold fallback, 17
    without the check; also with 0.9 and 0.99: the null steps the check removes were what
    held that warm PTC back). So it is off by default and on only where the spike was found,
    the PTC phases of a deep-tail cold start (:data:`DEEP_TAIL_RESIDUAL_CHECK`; docs/numerics.md,
    "The false Krylov stop")."""

    def __init__(self, bound: float):
        self.bound = bound
        self.start = self.scaled_rhs = self.last = None
        self.work = self.residual = None   # (no reference to the KSP or its PC is kept)

    def _scaled_norm(self, v: PETSc.Vec, d: PETSc.Vec) -> float:
        self.work.pointwiseMult(v, d)
        return self.work.norm()

    def __call__(self, ksp: PETSc.KSP, its: int, rnorm: float):
        R = PETSc.KSP.ConvergedReason
        rtol, atol, dtol, _ = ksp.getTolerances()
        context = ksp.getPC().getPythonContext()
        d = None if context.direct else context.d
        if its == 0:
            self.start, self.last, self.scaled_rhs = rnorm, None, None
            if d is not None:
                if self.work is None:
                    self.work, self.residual = ksp.getRhs().duplicate(), ksp.getRhs().duplicate()
                self.scaled_rhs = self._scaled_norm(ksp.getRhs(), d)
            return R.ITERATING
        if not math.isfinite(rnorm):
            return R.DIVERGED_NANORINF
        if rnorm <= max(rtol * self.start, atol):
            if self.scaled_rhs:
                ratio = self._scaled_norm(ksp.buildResidual(self.residual), d) / self.scaled_rhs
                falling = self.last is None or ratio < 0.9 * self.last
                self.last = ratio
                if ratio > self.bound and falling:
                    return R.ITERATING
            return R.CONVERGED_ATOL if rnorm < atol else R.CONVERGED_RTOL
        if rnorm >= dtol * self.start:
            return R.DIVERGED_DTOL
        return R.ITERATING


def install_residual_check(ksp: PETSc.KSP) -> ScaledResidualCheck | None:
    """Give ``ksp`` the :class:`ScaledResidualCheck` if its preconditioner is
    :class:`GalerkinMG`, it preconditions from the left, the check is on
    (``-pc_gmg_residual_check``) and no convergence test was chosen
    (``-ksp_convergence_test``). Returns the check (None: not installed)."""
    pc = ksp.getPC()
    if pc.getType() != PETSc.PC.Type.PYTHON or ksp.getPCSide() != PETSc.PC.Side.LEFT:
        return None
    context = pc.getPythonContext()
    if not isinstance(context, GalerkinMG):
        return None
    if PETSc.Options(ksp.getOptionsPrefix()).hasName("ksp_convergence_test"):
        return None
    bound = PETSc.Options(pc.getOptionsPrefix()).getReal("pc_gmg_residual_check",
                                                          RESIDUAL_CHECK)
    if bound <= 0.0:
        return None
    check = ScaledResidualCheck(bound)
    ksp.setConvergenceTest(check)
    return check


def factorise_instead(da: PETSc.DMDA, scene_options: dict | None = None,
                      prefix: str = "") -> bool:
    """Whether a grid is small enough (``-pc_gmg_direct_points``) that the solver should use a
    plain LU solve instead of this preconditioner inside GMRES: the same factorisation, without
    the Krylov iteration and the Python calls around it. The limit is read like every option of
    a solve's role (``options.ROLE_PREFIXES``): the prefixed command-line option
    (``-coarse_pc_gmg_direct_points``), else the unprefixed one, else the scene's
    ``solver.options``, else DIRECT_POINTS."""
    limit = int((scene_options or {}).get("pc_gmg_direct_points", DIRECT_POINTS))
    limit = PETSc.Options().getInt("pc_gmg_direct_points", limit)
    if prefix:
        limit = PETSc.Options(prefix).getInt("pc_gmg_direct_points", limit)
    return int(np.prod(da.getSizes())) <= limit
