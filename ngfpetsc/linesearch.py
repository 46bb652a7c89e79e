"""The step length of each Newton step: kept inside the domain, then a merit backtracking.

PETSc's line search is ``basic`` (full step); :class:`MeritLineSearch` is registered as its
pre-check and shortens the step Y before SNES takes X - Y. It owns the step-length policy of one
Newton phase - whether the merit backtracking runs (``merit``), which merits may accept a step
(``accept_plain``), the ``-ngf_precheck_monitor`` print - and records the step it
chose (``last_step``, read by the stall rules of ``ngfpetsc.newton.ConvergenceTest``). The
equations it evaluates (residual rows, bounds, the local law's g root) are the problem's.
"""
from __future__ import annotations

import math

import numpy as np
from petsc4py import PETSc

from . import parallel
from .problem import _EVENTS, HeapFlowProblem
from .pseudo_transient import SER
from .grid import G, V, fluidity_falls_linearly
from .wall_friction import held_active

MAX_HALVINGS = 40   # domain halvings of one step before it is taken anyway (then NaN backs off)
RESIDUAL_LIMIT = 1e150
"""The largest residual entry a PTC step may produce: SNES then takes the 2-norm of F, whose
squares overflow from about 1e154 (no-slip walls at 0.125 d, 24 deg: a step raised ln g by 439
at a corner node, every row stayed finite, the norm did not, DIVERGED_FNORM_NAN)."""


class MeritLineSearch:
    """Step control of one Newton phase (see the module docstring and :meth:`precheck`)."""

    def __init__(self, problem: HeapFlowProblem, merit: bool = True, accept_plain: bool = True,
                 monitor: bool = False, fluidity_step: str = "log",
                 pseudo_time: SER | None = None):
        """``pseudo_time``: a PTC phase's controller, which says when its steps move the
        fluidity linearly (``SER.linear_step``, ``-ngf_ptc_linear_step_dtau``)."""
        self.problem = problem
        self.merit = merit
        self.accept_plain = accept_plain
        self.monitor = monitor
        if fluidity_step not in ("log", "linear"):
            raise ValueError(f"fluidity_step: {fluidity_step!r} is not 'log' or 'linear'")
        self.fluidity_step = fluidity_step
        self.pseudo_time = pseudo_time
        self.last_step = 1.0           # the step length the last pre-check chose

    @property
    def linear(self) -> bool:
        """Whether this step moves the nodes where it lowers ln g linearly in (v, g):
        ``fluidity_step = "linear"``, or a PTC phase whose controller says so (its dtau, that
        of the step's Jacobian, changes only between steps)."""
        if self.fluidity_step == "linear":
            return True
        return self.pseudo_time is not None and self.pseudo_time.linear_step

    @property
    def _moved(self) -> bool:
        """Whether a trial point is not X - alpha Y (``_trial``): then SNES is given
        Y = X - (the chosen point). SNES's own evaluation at X - Y then differs from the trial
        point's in the last bits and costs a residual more per step (0.06 s of all residuals
        at W = 142, 0.5 d)."""
        return self.problem.eliminate_g or self.linear

    def precheck(self, X, Y):
        """The step length of each Newton step (SNES then takes X - Y with the basic line search).

        1. RSLS-active wall nodes are put exactly on their bound (:meth:`_land_on_bound`).
        2. The step is halved until the trial point passes ``HeapFlowProblem.step_ok`` at every
           node of every rank (a collective decision): g > 0 and finite always (ln g is the
           unknown), and mu < mu_2 unless ``solver.iterates = "extended"``.
        3. Backtracking on the row-scaled merit ``phi(a) = || D r(X - a Y) ||^2`` with
           D = 1 / (sum of |terms| of each row at X), frozen for the step, and r the residual
           with satisfied complementarity rows removed (``HeapFlowProblem.merit_rows``). Armijo
           condition ``phi(a) <= (1 - 2e-4 a) phi(0)``, quadratic-fit reductions within
           [0.1 a, 0.5 a].
           The row scaling is what makes this globalisation work on a creeping tail: the plain
           2-norm of F is blind to rows whose terms are 1e-20 (PETSc's ``bt`` on that norm
           rejects good Newton steps near the free surface and accepts useless ones in the
           tail). ``-ngf_linesearch none`` leaves step 3 out (then choose a PETSc line search).
        4. Local law (``eliminate_g``): every trial point has its g put on the root of its row
           (``HeapFlowProblem.eliminate_fluidity``), and Y is replaced by X - (the chosen trial
           point).
        5. ``linear`` (Newton phases, ``-ngf_fluidity_step``; PTC phases from dtau =
           ``-ngf_ptc_linear_step_dtau`` on): every trial
           point moves the nodes where the step lowers ln g linearly in (v, g)
           (``grid.fluidity_falls_linearly``), the path tangent to the Newton step at alpha = 0
           (so the Armijo condition keeps its meaning), and Y becomes X - (the chosen point).
           With the local law's elimination (4.) only the linear v survives: g goes onto its
           row's root, as with every step there.

        Returns True when Y was changed.
        """
        pb = self.problem
        with _EVENTS["Precheck"]:
            comm = X.getComm().tompi4py()
            changed = self._land_on_bound(X, Y) if pb.uses_vi else False
            T = X.duplicate()
            alpha = 1.0
            moved = self._moved
            for _ in range(MAX_HALVINGS):
                if moved:
                    self._trial(T, X, Y, alpha)
                else:
                    T.waxpy(-alpha, Y, X)
                ok = parallel.on_all(comm, pb.step_ok(pb.patch(T)))
                if ok:
                    break
                alpha *= 0.5
            if not self.merit:      # (the merit backtracking rejects non-finite merits itself)
                alpha = self._finite_residual(T, X, Y, alpha, comm)
            alpha_domain = alpha
            if self.merit:
                alpha = self._backtrack(X, Y, T, alpha, comm)
            alpha_taken = alpha
            if moved:                 # SNES takes X - Y: make that the trial point
                self._trial(T, X, Y, alpha)
                Y.waxpy(-1.0, T, X)
                changed, alpha = True, 1.0
            T.destroy()
            self.last_step = alpha_taken
            if self.monitor:
                PETSc.Sys.Print(f"    pre-check: domain {alpha_domain:.3g}, step {alpha_taken:.3g}"
                                + self._lng_change(Y, alpha))
            if alpha == 0.0:        # no step (a direction that is not finite stays out)
                Y.zeroEntries()
                return True
            if alpha < 1.0:
                Y.scale(alpha)
                return True
            return changed

    def _lng_change(self, Y, alpha: float) -> str:
        """The monitor's account of how far the step moves ln g: its largest decrease (with the
        node) and increase, all ranks. A Newton step in ln g lowers ln g by at most about one
        on a row linear in g (ln g + (g* - g) / g >= ln g - 1): where the decrease sits at -1,
        that bound paces the solve (docs/numerics.md, "The cold start")."""
        grid = self.problem.grid
        (xs, ys), (xm, ym) = grid.da.getCorners()
        d = -alpha * Y.getArray().reshape(ym, xm, 2)[..., 1]      # SNES takes X - alpha Y
        low = None
        if d.size:
            j, i = np.unravel_index(int(np.argmin(d)), d.shape)
            low = (float(d[j, i]), float(grid.x[xs + i]), float(grid.z[ys + j]), float(d.max()))
        rows = [r for r in Y.getComm().tompi4py().allgather(low) if r is not None]
        if not rows:
            return ""
        dmin, x, z, _ = min(rows)
        return (f", ln g change {dmin:+.3g} (x = {x:g}, z = {z:g}) to "
                f"{max(r[3] for r in rows):+.3g}")

    def _finite_residual(self, T, X, Y, alpha: float, comm) -> float:
        """Halve a step without merit backtracking (PTC) until the residual at the trial point
        T (``_trial``) is finite on every rank. The domain check guarantees finite fields,
        not a finite residual: with the extended iterates of no-slip walls a PTC step reached
        mu = 1e14 mu_2, the next residual overflowed, and the solve ended in
        DIVERGED_FNORM_NAN. Where T is X - alpha Y the evaluation is the one SNES makes next
        (``evaluate``'s cache), so a finite step costs nothing. Finite means below
        :data:`RESIDUAL_LIMIT` too, so that the residual's norm is finite. Where no halving gives
        one (a direction that is not finite) the step is 0 and the phase ends
        (``newton.ConvergenceTest``)."""
        pb = self.problem
        for _ in range(MAX_HALVINGS):
            with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
                p, _ = pb.evaluate(T)
                R = np.abs(p.owned_rows(p.R))
                finite = bool(np.all(np.isfinite(R))) and float(R.max(initial=0.0)) < RESIDUAL_LIMIT
            if parallel.on_all(comm, finite and pb.step_ok(p)):
                return alpha
            alpha *= 0.5
            if self._moved:
                self._trial(T, X, Y, alpha)
            else:
                T.waxpy(-alpha, Y, X)
        return 0.0

    def _project(self, T: PETSc.Vec):
        """Wall ell >= 0 (what SNESVI's line search does to a trial point)."""
        pb = self.problem
        if pb.uses_vi:
            (xs, _), (xm, ym) = pb.grid.da.getCorners()
            a = T.getArray().reshape(ym, xm, 2)
            i = xs + np.arange(xm)
            wall = pb.grid.is_wall(i)
            a[:, wall, 0] = np.maximum(a[:, wall, 0], 0.0)

    def _trial(self, T: PETSc.Vec, X: PETSc.Vec, Y: PETSc.Vec, a: float):
        """T = X - a Y (with :attr:`linear` moved linearly in (v, g) where it
        lowers ln g, ``grid.fluidity_falls_linearly``), projected onto the wall bounds (VI)
        and, for the local law, with every g on the root of its row
        (``HeapFlowProblem.eliminate_fluidity``)."""
        pb = self.problem
        if self.linear:
            x = X.getArray(readonly=True).reshape(-1, 2)
            y = Y.getArray(readonly=True).reshape(-1, 2)
            t = T.getArray().reshape(-1, 2)
            t[:, V], t[:, G] = fluidity_falls_linearly(x[:, V], x[:, G], -a * y[:, V],
                                                       -a * y[:, G])
            del x, y, t         # (the arrays are released before the projection's scatter)
        else:
            T.waxpy(-a, Y, X)
        self._project(T)
        if pb.eliminate_g:
            pb.eliminate_fluidity(T)

    def _backtrack(self, X, Y, T, alpha: float, comm, max_steps: int = 30) -> float:
        """Armijo backtracking from the largest step in the domain, on two merits at once.

        A step is accepted when *either* merit satisfies the Armijo condition: the row-scaled
        ``||D r||^2`` (D = 1 / R_abs(X), frozen: every row relative to its own size, which sees
        the creeping tail) or the plain ``||r||^2`` (which sees the flowing layer, where the
        Newton step does its work). Each alone lets the other part of the domain veto good
        steps: the scaled merit alone took 32 Newton iterations on W = 19, 1 d (10 with both)
        and 215 on W = 19, H = 60 (14 with both); the plain norm alone stalled the deep cases
        (docs/numerics.md). The Newton direction descends on both (any fixed diagonal
        scaling). ``accept_plain = False`` (``-ngf_linesearch scaled``, the SNESVI fallback,
        and the stages of a solve that start from an interpolated solution:
        ``solver.LINESEARCH_PLAIN_ON_REFINED``; set by the strategy through ``newton.Run``)
        uses the scaled merit alone.
        """
        pb = self.problem
        p0, _ = pb.evaluate(X)
        D = 1.0 / np.maximum(p0.owned_rows(p0.R_abs), np.finfo(float).tiny)

        def merits(rows, ok):
            with np.errstate(over="ignore", invalid="ignore"):     # an overflow is an inf merit
                local = (float(np.sum((rows * D) ** 2)), float(np.sum(rows ** 2))) if ok else \
                    (math.inf, math.inf)
            if not parallel.on_all(comm, ok):
                return math.inf, math.inf
            return tuple(parallel.total(comm, x) for x in local)

        def phi(a):
            self._trial(T, X, Y, a)
            p, _ = pb.evaluate(T)
            ok = pb.step_ok(p)
            return merits(pb.merit_rows(p) if ok else None, ok)

        phi0, plain0 = merits(pb.merit_rows(p0), True)
        # no finite merit at any trial point: no step (the phase then ends, newton.py); the
        # first trial length taken instead overflowed the next residual (DIVERGED_FNORM_NAN)
        best_a, best = 0.0, math.inf
        for _ in range(max_steps):
            f, plain = phi(alpha)
            if f < best:
                best_a, best = alpha, f
            armijo = 1.0 - 2e-4 * alpha
            if f <= armijo * phi0 or (self.accept_plain and plain <= armijo * plain0):
                return alpha
            # quadratic through phi0, slope -2 phi0 (Newton direction) and phi(alpha)
            curv = (f - phi0 + 2.0 * phi0 * alpha) / alpha**2 if math.isfinite(f) else math.inf
            a_min = phi0 / curv if curv > 0 and math.isfinite(curv) else 0.0
            alpha = min(max(a_min, 0.1 * alpha), 0.5 * alpha)
        return best_a

    def _land_on_bound(self, X, Y) -> bool:
        """Make the step put RSLS's active wall nodes exactly on the bound v = 0.

        RSLS treats a wall node with 0 < v <= 1e-8 and R > 0 as active and leaves it out of the
        step, so it would keep a spurious slip forever; in a deep creeping tail every wall
        velocity is below 1e-8, and the frozen values corrupt the wall gradients. Setting the
        step to v there (X - Y = 0) completes the projection that the active set stands for.
        """
        pb = self.problem
        p, _ = pb.evaluate(X)
        i = p.i[p.own]
        wall = pb.grid.is_wall(i)
        ell = p.ell[p.own]
        frozen = wall & held_active(ell, p.R[2 * p.own])
        if frozen.any():
            y = Y.getArray().reshape(-1, 2)
            y[frozen, 0] = ell[frozen]
        return parallel.on_any(X.getComm(), bool(frozen.any()))
