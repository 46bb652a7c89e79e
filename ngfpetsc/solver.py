"""Newton (SNES) and SNESVI solves of a scene, with initial guess and continuation.

* Friction walls: ``vinewtonrsls`` (reduced-space active set) with the bound v_wall >= 0;
  frictionless and no-slip walls, the semismooth wall rows of the field-split presets and the
  smoothed wall law of the local rheology: plain ``newtonls``. ``-snes_type`` overrides.
* Globalisation (``_globalized``): Newton with PETSc's ``basic`` line search behind the
  pre-check ``HeapFlowProblem.precheck`` (steps kept inside g > 0, mu < mu_2, then a row-scaled
  merit backtracking), and pseudo-transient continuation when that stalls. A residual evaluated
  outside the domain is NaN.
* Convergence is judged row by row: max_i |F_i| / (sum of |terms| of row i) < pointwise_rtol,
  so rows of the creeping tail, whose terms are 30 decades below the surface rows, converge
  relative to their own size (a global 2-norm would not see them).
* Initial guess: the x-invariant column (``ngfpetsc.column``) at the same angle, on the coarsest
  grid of a grid sequence (``ngfpetsc.sequencing``); each finer grid starts from the interpolated
  coarser solution. Narrow deep channels are solved by continuation in depth (``depth_plan``).
  A failed cold start on friction walls is retried from the column with 0.6 of the wall drag,
  then by continuation in theta from a steeper angle.
* The local rheology runs its grid levels at eps = ``LOCAL_EPS_FIRST`` and reaches the scene's
  eps by an adaptive continuation (``_continue_local_eps``), with g eliminated at every step.
* Warm starts (``X0``: sweeps, flow-rate control) run pseudo-transient continuation from a large
  first step on the scene's grid, and fall back to a cold solve.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from petsc4py import PETSc

from . import interrupt
from .column import column_profile, require_steady_flow
from .fluidity import smooth_excess
from .grid import (G, V, Grid, can_mirror, create_grid, fields_from_state, gather_fields,
                   state_from_fields)
from .multigrid import attach_grid, factorise_instead
from .options import BASE, OptionsScope, preset
from .presets import is_fieldsplit, reduced_space_ok
from .problem import G_FLOOR, HeapFlowProblem
from .pseudo_transient import SER
from .quantities import flow_rate as flow_rate_of
from .scene import Scene
from .sequencing import depth_steps, extend_depth, levels, prolong

_REASONS = {getattr(PETSc.SNES.ConvergedReason, k): k for k in dir(PETSc.SNES.ConvergedReason)
            if not k.startswith("_") and isinstance(getattr(PETSc.SNES.ConvergedReason, k), int)}


class OptionError(ValueError):
    """A PETSc option that would change the equations the scene asks for."""


def reason_name(code: int) -> str:
    return _REASONS.get(code, str(code))


@dataclass
class Solution:
    scene: Scene
    grid: Grid
    X: PETSc.Vec | None
    problem: HeapFlowProblem | None
    converged: bool
    reason: str
    snes_its: int = 0
    ksp_its: int = 0
    wall_time_s: float = 0.0
    pointwise_error: float = 0.0
    history: list = field(default_factory=list)
    continuation: list = field(default_factory=list)
    static: bool = False
    options: dict = field(default_factory=dict)
    levels: list = field(default_factory=list)
    control: dict | None = None
    snes_its_total: int = 0
    ksp_its_total: int = 0
    phases: list = field(default_factory=list)
    dynamic: dict | None = None
    factor_code: int = 0     # MUMPS INFOG(1) of a failed factorisation (0: none failed)

    def flow_rate(self) -> float:
        """Q* = (1/W) integral of v over the cross-section (collective; every rank gets it)."""
        if self.static:
            return 0.0
        u = gather_fields(self.grid, self.X)
        q = None if u is None else flow_rate_of(self.grid.x, self.grid.dz, u[..., V])
        return self.grid.da.getComm().tompi4py().bcast(q, root=0)

    @property
    def factor_error(self) -> str | None:
        if not self.factor_code:
            return None
        what = MUMPS_MEANING.get(self.factor_code, "see the MUMPS manual")
        return f"the MUMPS factorisation failed (INFOG(1) = {self.factor_code}: {what})"


def _opt(name, default, kind):
    opts = PETSc.Options()
    if not opts.hasName(name):
        return default
    return {float: opts.getReal, int: opts.getInt, str: opts.getString, bool: opts.getBool}[kind](name)


def initial_guess(problem: HeapFlowProblem, drag_factor: float = 1.0,
                  kind: str | None = None) -> PETSc.Vec:
    """A guess inside the physical domain, built from the x-invariant column.

    * friction walls: the width-averaged column with wall drag drag_factor mu_w / W
      (``column_profile``; see ``GUESS_RETRIES`` for drag_factor < 1);
      frictionless: the exact column; no-slip: the column with drag mu_s / W times the
      parabola 4 x (W - x) / W^2, which vanishes on the walls;
    * then g is raised wherever the guess would have mu >= 0.95 mu_2 (and kept > 0), so the
      first residual is evaluated inside the domain.

    ``kind`` (default ``solver.initial_guess``): 'column', or the deliberately poor 'uniform'
    and 'zero_velocity' starts of the robustness study (the retries always use 'column').
    """
    sc, gr = problem.scene, problem.grid
    m, walls = sc.material, sc.effects.walls
    drag = {"friction": sc.effects.mu_w * drag_factor, "frictionless": 0.0,
            "no_slip": m.mu_s}[walls] / gr.W
    v1, g1 = column_profile(gr.z, gr.dz, gr.H, sc.theta, m, wall_drag=drag)
    if not g1.any():    # the drag stops the whole column (just above yield): no drag instead
        v1, g1 = column_profile(gr.z, gr.dz, gr.H, sc.theta, m)
    if sc.effects.rheology == "local":      # static zones: the regularised law's creep at mu = 0
        s_eps = smooth_excess(np.array(-m.mu_s), float(sc.effects.local_eps))[0]
        creep = np.sqrt(m.phi * np.cos(sc.theta) * gr.z) * m.I_0 * s_eps / ((m.mu_s + s_eps) * m.mu_2)
        g1 = np.maximum(g1, creep)
    # Floored at 1e-12 max g: below that the guess's tail rows are wrong (pointwise error 1
    # below z = 90 d on W = 142, H = 140, 1 d), yet the exact column tail there gave a slower
    # cold solve (137 Newton iterations against 56: the first steps are cut to 1e-8 by the
    # domain check instead of 0.06).
    g1 = np.maximum(g1, max(1e-12 * float(g1.max()), G_FLOOR))  # inside the domain
    X = gr.da.createGlobalVec()
    (xs, ys), (xm, ym) = gr.da.getCorners()
    a = X.getArray().reshape(ym, xm, 2)
    shape = np.ones(xm)
    if walls == "no_slip":
        x = gr.x[xs:xs + xm]
        shape = 4.0 * x * (gr.W - x) / gr.W**2
    kind = kind or sc.solver.get("initial_guess", "column")
    if kind == "uniform":                  # robustness tests: no structure at all
        v1, g1 = np.full_like(v1, v1.mean()), np.full_like(g1, g1.mean())
    elif kind == "zero_velocity":
        v1 = np.zeros_like(v1)
    v = v1[ys:ys + ym, None] * shape[None, :]
    a[..., V], a[..., G] = state_from_fields(v, g1[ys:ys + ym, None] + 0.0 * v)
    return make_feasible(problem, X)


def make_feasible(problem: HeapFlowProblem, X: PETSc.Vec) -> PETSc.Vec:
    """Raise g where a start has mu >= 0.95 mu_2 (v kept), and nowhere else.

    Applied to guesses and to interpolated solutions alike, so it must not floor g: a creeping
    tail of a solution legitimately reaches g = 1e-30 and below (an earlier floor of 1e-12 max g
    here cut the interpolated W = 142, H = 140 tail at z = 98 d, and the fine grid then spent
    40 Newton iterations rebuilding it). Only g below the residual's floating-point domain
    (``problem.G_FLOOR``, a guess's exact zero) is raised to it.
    """
    p = problem.patch(X)
    a = X.getArray().reshape(p.ym, p.xm, 2)
    v, g = fields_from_state(a[..., V], a[..., G])
    g_min = np.maximum(p.gradient.s / (0.95 * problem.material.mu_2),
                       G_FLOOR).reshape(p.ym, p.xm)
    a[..., V], a[..., G] = state_from_fields(v, np.maximum(g, g_min))   # v kept, g raised
    return X


def scene_grid(scene: Scene, H: float, dx: float, dz: float, comm=None, mms=None) -> Grid:
    """The grid of one solve stage: the half width (``Grid.mirror``) where the scene allows it
    (``geometry.symmetry = "auto"``, W/dx even; not for manufactured solutions, which need not
    be symmetric), else the full width."""
    W = scene.geometry.W
    mirror = mms is None and scene.geometry.symmetry == "auto" and can_mirror(W, dx)
    return create_grid(W, H, dx, dz, comm=comm, mirror=mirror)


def _mpi_max():
    from mpi4py import MPI
    return MPI.MAX


def _name_fields(snes: PETSc.SNES, grid: Grid):
    """Give a fieldsplit PC its two fields by index set (the SNES has no DM, see below)."""
    pc = snes.getKSP().getPC()
    if pc.getType() != PETSc.PC.Type.FIELDSPLIT:
        return
    start, end = snes.getFunction()[0].getOwnershipRange()
    comm = grid.da.getComm()
    isv = PETSc.IS().createStride((end - start) // 2, first=start, step=2, comm=comm)
    isg = PETSc.IS().createStride((end - start) // 2, first=start + 1, step=2, comm=comm)
    pc.setFieldSplitIS(("v", isv), ("g", isg))


STALL_STEP = 1e-3   # a merit line search that keeps choosing shorter steps than this has stalled
STALL_COUNT = 4
STALL_WINDOW = 10   # ... and so has a Newton phase whose scaled residual fell less than 2x in 10
PTC_STALL_WINDOW = 60   # a PTC phase whose scaled residual fell less than 2x in 60 iterations
LOCAL_STALL_WINDOW = 30
"""The local law's Newton phase (g eliminated) is allowed 30 iterations to halve its residual:
each step moves the yield surface only by about eps, and at eps <= 3e-4 on 0.125 d the merit
search takes steps of 0.1 for 20 to 40 iterations before the quadratic phase."""
LOCAL_PTC_DTAU0 = 0.1
"""First pseudo-time step of the local law's PTC phase: W = 19, 0.125 d, eps = 1e-2 converges
in 60 PTC iterations from 0.1 and diverges (v of -1e3) from 1 and from 10."""


MUMPS_WORKSPACE_ERRORS = {-8, -9, -11, -12, -14, -15, -17, -20}
"""INFOG(1) values of a MUMPS factorisation whose working space was estimated too small
(numerical pivoting added fill: W = 30, H = 30, 0.25 d on 3 ranks stopped with -8)."""
MUMPS_WORKSPACE_RETRIES = (100, 400)   # -mat_mumps_icntl_14: percent added to the estimate


def _newton(problem: HeapFlowProblem, X: PETSc.Vec, verbose: bool, label: str = "",
            phase: str = "newton", max_it: int | None = None,
            dtau0: float | None = None) -> Solution:
    """:func:`_newton_once`, again from the same start with more MUMPS working space
    (``MUMPS_WORKSPACE_RETRIES``) when a factorisation ran out of it."""
    start = X.copy()
    sol = _newton_once(problem, X, verbose, label, phase, max_it, dtau0)
    for pct in MUMPS_WORKSPACE_RETRIES:
        if sol.converged or sol.factor_code not in MUMPS_WORKSPACE_ERRORS:
            break
        if verbose:
            PETSc.Sys.Print(f"  {label}{sol.factor_error}; again with -mat_mumps_icntl_14 {pct}")
        start.copy(X)
        its, kits = sol.snes_its, sol.ksp_its
        sol = _newton_once(problem, X, verbose, label, phase, max_it, dtau0,
                           extra={"mat_mumps_icntl_14": pct,
                                  "gmg_mg_coarse_mat_mumps_icntl_14": pct})
        sol.snes_its += its
        sol.ksp_its += kits
    start.destroy()
    return sol


def factor_code(pc: PETSc.PC) -> int:
    """INFOG(1) of the MUMPS factorisation behind a preconditioner: an LU PC, or the direct or
    coarsest solve of the multigrid preset (0: no MUMPS factor in use, or it succeeded)."""
    if pc.getType() == PETSc.PC.Type.PYTHON:
        ctx = pc.getPythonContext()
        inner = getattr(ctx, "inner", None)
        if inner is None:
            return 0
        pc = inner if getattr(ctx, "direct", False) else inner.getMGCoarseSolve().getPC()
    try:
        if pc.getType() != PETSc.PC.Type.LU or pc.getFactorSolverType() != "mumps":
            return 0
        return int(pc.getFactorMatrix().getMumpsInfog(1))
    except PETSc.Error:
        return 0


MUMPS_MEANING = {-8: "integer workspace too small", -9: "real workspace too small",
                 -10: "numerically singular matrix", -13: "memory allocation failed",
                 -11: "real workspace too small for the solution",
                 -12: "real workspace too small for the iterative refinement",
                 -14: "integer workspace too small for the solution",
                 -15: "integer workspace too small for the iterative refinement",
                 -17: "internal send buffer too small", -20: "internal receive buffer too small"}


def _newton_once(problem: HeapFlowProblem, X: PETSc.Vec, verbose: bool, label: str = "",
                 phase: str = "newton", max_it: int | None = None,
                 dtau0: float | None = None, extra: dict | None = None) -> Solution:
    """One SNES solve from X (updated in place); ``extra``: options over the preset's.

    ``phase = "newton"``: Newton with the row-scaled merit line search of
    ``HeapFlowProblem.precheck``; stops early (DIVERGED_LINE_SEARCH) when the search has chosen
    steps shorter than ``STALL_STEP`` ``STALL_COUNT`` times in a row, or when the scaled
    residual has not halved over ``STALL_WINDOW`` iterations.
    ``phase = "ptc"``: pseudo-transient continuation (``ngfpetsc.pseudo_transient``), full steps
    within the physical domain; stopped when the scaled residual has not halved over
    ``PTC_STALL_WINDOW`` iterations. ``dtau0``: its first pseudo-time step (default
    ``-ngf_ptc_dtau0``, 10).
    """
    sc, gr = problem.scene, problem.grid
    tol = _opt("-ngf_pointwise_rtol", float(sc.solver["pointwise_rtol"]), float)
    if max_it is None:
        max_it = _opt("-ngf_max_it", int(sc.solver["max_it"]), int)
    defaults = dict(BASE)
    defaults["snes_type"] = "vinewtonrsls" if problem.uses_vi else "newtonls"
    defaults["snes_max_it"] = max_it
    history: list = []
    ptc = None
    if phase == "ptc":
        if dtau0 is None:
            dtau0 = _opt("-ngf_ptc_dtau0", LOCAL_PTC_DTAU0 if problem.eliminate_g else 10.0, float)
        ptc = SER(dtau=dtau0,
                  power=_opt("-ngf_ptc_power", 2.0, float))
    problem.ptc_shift = ptc.shift if ptc else 0.0
    problem.merit_linesearch = phase == "newton" and \
        _opt("-ngf_linesearch", "merit", str) != "none"
    label = label + ("[ptc] " if ptc else "")
    name = sc.solver["preset"]
    if problem.uses_vi and not reduced_space_ok(name):
        name = "lu"     # SNESVI's reduced-space matrices are not on the multigrid's grid
    if not reduced_space_ok(name) and factorise_instead(gr.da, sc.solver["options"]):
        name = "lu"     # a grid the multigrid would factorise anyway: LU without GMRES
    if problem.eliminate_g and not reduced_space_ok(name):
        # the local law's eps continuation needs exact Newton steps: with the multigrid
        # (GMRES to 1e-4, also to 1e-10) it stopped at eps = 0.0092 on W = 19, 0.125 d, 28 deg
        name = "lu"
    chosen = dict(preset(name))
    if "fieldsplit_g_pc_telescope_reduction_factor" in chosen:   # gather onto one rank
        chosen["fieldsplit_g_pc_telescope_reduction_factor"] = gr.da.getComm().getSize()
    with OptionsScope(defaults, chosen, extra or {}, sc.solver["options"]) as scope:
        snes = PETSc.SNES().create(comm=gr.da.getComm())
        # no setDM: SNESVI (RSLS) rewires the DM it is given to reduced-size vectors
        F = gr.da.createGlobalVec()
        J = gr.da.createMatrix()
        snes.setFunction(problem.residual, F)
        snes.setJacobian(problem.jacobian, J)
        snes.setFromOptions()
        _name_fields(snes, gr)
        attach_grid(snes.getKSP().getPC(), gr.da)
        if snes.getType().startswith("vi"):
            lo, hi = problem.bounds()
            snes.setVariableBounds(lo, hi)
        elif problem.uses_vi:
            raise OptionError(
                f"-snes_type {snes.getType()}: solver.complementarity = 'vi' needs a "
                "variational-inequality SNES (vinewtonrsls, vinewtonssls); "
                f"{snes.getType()} would drop the wall bound v >= 0. Leave -snes_type out, or "
                "use solver.complementarity = 'semismooth'")
        snes.setLineSearchPreCheck(problem.precheck)
        max_it = snes.getTolerances()[3]
        stalled = [0]
        window = LOCAL_STALL_WINDOW if problem.eliminate_g else STALL_WINDOW

        def converged(snes, it, norms):
            if interrupt.requested(snes.getComm()):
                return PETSc.SNES.ConvergedReason.DIVERGED_FUNCTION_DOMAIN  # see interrupt.check
            fnorm = norms[2]
            if not math.isfinite(fnorm):
                return PETSc.SNES.ConvergedReason.DIVERGED_FNORM_NAN
            err = problem.pointwise_error(snes.getSolution())
            entry = {"it": it, "fnorm": fnorm, "pointwise": err,
                     "scaled_norm": problem.last_scaled_norm,
                     "ksp_its": snes.getLinearSolveIterations()}   # cumulative
            if ptc:
                entry["dtau"] = ptc.dtau
                problem.ptc_shift = 1.0 / ptc.update(problem.last_scaled_norm)
            history.append(entry)
            if verbose:
                extra = f"  dtau {entry['dtau']:8.2e}" if ptc else ""
                PETSc.Sys.Print(f"  {label}newton {it:3d}  |F| {fnorm:9.3e}  "
                                f"pointwise {err:9.3e}{extra}")
            if err < tol:
                return PETSc.SNES.ConvergedReason.CONVERGED_FNORM_RELATIVE
            if it >= max_it:
                return PETSc.SNES.ConvergedReason.DIVERGED_MAX_IT
            if ptc and it >= PTC_STALL_WINDOW and \
                    entry["scaled_norm"] > 0.5 * history[-1 - PTC_STALL_WINDOW]["scaled_norm"]:
                return PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH
            if it > 0 and problem.merit_linesearch:
                stalled[0] = stalled[0] + 1 if problem.last_step < STALL_STEP else 0
                if stalled[0] >= STALL_COUNT:
                    return PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH
                if it >= window and \
                        entry["scaled_norm"] > 0.5 * history[-1 - window]["scaled_norm"]:
                    return PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH
            return PETSc.SNES.ConvergedReason.ITERATING

        snes.setConvergenceTest(converged)
        if problem.eliminate_g:
            problem.eliminate_fluidity(X)
        t0 = time.perf_counter()
        snes.solve(None, X)
        interrupt.check(snes.getComm())
        wall = time.perf_counter() - t0
        code = snes.getConvergedReason()
        if code > 0 and problem.complementarity and problem.snap_to_bound(X):
            # RSLS freezes wall nodes within 1e-8 of the bound, and the semismooth rows meet
            # v >= 0 only to the linear solver's accuracy (-1e-177 after an inexact Krylov
            # solve); put them on the bound and re-check
            history.append({"it": history[-1]["it"] if history else 0, "fnorm": math.nan,
                            "pointwise": problem.pointwise_error(X), "snapped": True})
            if history[-1]["pointwise"] >= tol:
                code = PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH
        factor = factor_code(snes.getKSP().getPC()) if code < 0 else 0
        sol = Solution(scene=sc, grid=gr, X=X, problem=problem, converged=code > 0,
                       reason=reason_name(code), snes_its=snes.getIterationNumber(),
                       ksp_its=snes.getLinearSolveIterations(), wall_time_s=wall,
                       pointwise_error=history[-1]["pointwise"] if history else math.inf,
                       history=history, options=scope.in_force(),
                       phases=[{"phase": phase, "its": snes.getIterationNumber(),
                                "converged": code > 0, "reason": reason_name(code)}])
        sol.factor_code = factor
        snes.destroy()
        F.destroy()
        J.destroy()
    problem.ptc_shift = 0.0
    return sol


NEWTON_PHASE_MAX_IT = 40
LOCAL_NEWTON_MAX_IT = 80
WARM_PTC_DTAU0 = 1000.0
"""First pseudo-time step of a warm start. From the solution at a neighbouring angle the merit
line search takes steps of 0.01 (the near-onset sensitivity of the local source, see
docs/numerics.md) and PTC from dtau 10 needs 95 iterations; from dtau 1000: W = 142, H = 140,
1 d, 24 -> 23.5 deg, 17 iterations (6.6 s against 28.6 s for the cold solve); 22.5 -> 22 deg,
22 (8.5 s against 28 s); W = 19, 0.25 d, 28 -> 27 deg, 10 (1.1 s against 0.9 s cold)."""
WARM_MAX_IT = 60


def _globalized(problem: HeapFlowProblem, X: PETSc.Vec, verbose: bool, label: str = "") -> Solution:
    """Solve from X with the scene's globalisation (``solver.globalization``).

    ``auto``: Newton with the merit line search (at most ``NEWTON_PHASE_MAX_IT`` iterations,
    stopped early when it stalls); if that fails, pseudo-transient continuation from the same
    starting point. ``newton`` or ``ptc``: only that phase.
    """
    mode = _opt("-ngf_globalization", problem.scene.solver["globalization"], str)
    if mode != "auto":
        return _newton(problem, X, verbose, label, phase=mode)
    max_it = _opt("-ngf_max_it", int(problem.scene.solver["max_it"]), int)
    start = X.copy()
    first = _newton(problem, X, verbose, label, phase="newton",
                    max_it=min(LOCAL_NEWTON_MAX_IT if problem.eliminate_g else NEWTON_PHASE_MAX_IT,
                               max_it))
    if first.converged:
        start.destroy()
        return first
    if verbose:
        PETSc.Sys.Print(f"  {label}Newton stopped ({first.reason}); pseudo-transient "
                        "continuation from the same start")
    start.copy(X)
    start.destroy()
    sol = _newton(problem, X, verbose, label, phase="ptc", max_it=max_it)
    sol.snes_its += first.snes_its
    sol.ksp_its += first.ksp_its
    sol.wall_time_s += first.wall_time_s
    sol.history = first.history + sol.history
    sol.phases = first.phases + sol.phases
    return sol


def solve(scene: Scene, X0: PETSc.Vec | None = None, mms=None, verbose: bool = True,
          comm=None, coarse: Solution | None = None) -> Solution:
    """Solve the steady problem of ``scene``; raises :class:`NoFlowError` where none exists.

    Without ``X0`` (and ``solver.grid_sequence = "auto"``) the solve runs on the grid sequence of
    ``ngfpetsc.sequencing.levels``, each level started from the previous one; ``coarse``, a
    converged solution of the same scene on a coarser grid, stands for those levels (the
    scene's grid then starts from it interpolated, as the last level of a sequence would:
    W = 142, H = 140, 0.5 d from 1 d: 11 Newton iterations, against 25 for the same start
    taken as a warm start ``X0``). Returns the
    :class:`Solution` on the scene's grid, or, when a stage fails, that stage's unconverged
    solution (``converged`` False; the caller decides whether that is an error). ``levels``
    records every stage.
    """
    if scene.effects.form == "dynamic" and mms is None:
        from .dynamic import solve_dynamic     # (dynamic does not import this module)
        return solve_dynamic(scene, solve, verbose=verbose, comm=comm)
    g = scene.geometry
    m = scene.material
    if mms is None and math.tan(scene.theta) <= m.mu_s:
        grid = scene_grid(scene, g.H, g.dx, g.dz, comm)
        return Solution(scene=scene, grid=grid, X=None, problem=None, converged=True,
                        reason="STATIC: tan(theta) <= mu_s, no part of the layer yields",
                        static=True)
    if mms is None:
        require_steady_flow(scene.theta, m)
    verbose = verbose and not PETSc.Options().getBool("-ngf_quiet", False)
    sequence = _opt("-ngf_grid_sequence", scene.solver["grid_sequence"], str)
    warm_its = warm_ksp = 0
    grid = scene_grid(scene, g.H, g.dx, g.dz, comm, mms) if X0 is not None else None
    if X0 is not None and X0.getSize() != grid.dofs:
        X0 = None        # a start from another grid layout: solve cold
    if X0 is not None and mms is None and sequence == "auto":
        # A warm start (sweeps, flow-rate control) gets pseudo-transient continuation with a
        # large first step, WARM_PTC_DTAU0; if that fails, a cold solve with grid sequencing.
        t_warm = time.perf_counter()
        problem = HeapFlowProblem(scene, grid)
        X = X0.copy()
        sol = _newton(problem, X, verbose, label="[warm start] ", phase="ptc",
                      max_it=min(WARM_MAX_IT, _opt("-ngf_max_it", int(scene.solver["max_it"]), int)),
                      dtau0=_opt("-ngf_warm_ptc_dtau0", WARM_PTC_DTAU0, float))
        if sol.converged:
            sol.levels = [_stage_record(sol, g.H, [g.dx, g.dz], warm_start=True)]
            sol.snes_its_total, sol.ksp_its_total = sol.snes_its, sol.ksp_its
            sol.wall_time_s = time.perf_counter() - t_warm
            return sol
        if verbose:
            PETSc.Sys.Print(f"  warm start failed ({sol.reason}); cold solve with grid sequencing")
        warm_its, warm_ksp = sol.snes_its, sol.ksp_its
        X.destroy()
        X0 = None
    plan = [(g.dx, g.dz)]
    if sequence == "auto" and X0 is None and mms is None and coarse is None:
        plan = levels(g.W, g.H, g.dx, g.dz, coarsest=1.0)
    t0 = time.perf_counter()
    records, total, total_ksp, continued = [], 0, 0, []
    prev = None
    depths = [g.H]
    depth_mode = _opt("-ngf_depth_continuation", scene.solver["depth_continuation"], str)
    if X0 is None and mms is None and coarse is None:
        depths = depth_plan(scene, plan[0][1], depth_mode)
    eps_target = float(scene.effects.local_eps)
    steps = X0 is None and mms is None and scene.effects.rheology == "local" \
        and eps_target < LOCAL_EPS_FIRST
    while True:
        stages = [(plan[0], H, None) for H in depths[:-1]] + [(lv, g.H, None) for lv in plan]
        if steps:     # grid levels at the first eps, then (below) the eps continuation
            stages = [(lv, g.H, LOCAL_EPS_FIRST) for lv in plan]
        prev, coarse = coarse, None     # a given coarse solution serves the first pass only
        n_before = len(records)
        for k, ((dx, dz), H, eps) in enumerate(stages):
            changes = {}
            if (dx, dz) != (g.dx, g.dz):
                changes["geometry.spacing"] = [dx, dz]
            if H != g.H:
                changes["geometry.H"] = H
            if eps is not None:
                changes["effects.local_eps"] = eps
            sc = scene.replace(**changes) if changes else scene
            grid = scene_grid(scene, H, dx, dz, comm, mms=mms)
            # an interpolated start: steps are judged by the scaled merit alone
            refined = prev is not None and not LINESEARCH_PLAIN_ON_REFINED
            problem = HeapFlowProblem(sc, grid, mms=mms, accept_plain=False if refined else None)
            if prev is not None and prev.grid.H < H:
                X = make_feasible(problem, extend_depth(prev.grid, prev.X, grid))
            elif prev is not None:
                X = make_feasible(problem, prolong(prev.grid, prev.X, grid))
            elif X0 is not None:
                X = X0.copy()
            elif mms is not None:
                from .mms import initial_guess as mms_guess
                X = mms_guess(mms, grid)
            else:
                X = initial_guess(problem)
            if verbose and len(stages) > 1:
                PETSc.Sys.Print(f"  stage {k + 1}/{len(stages)}: H = {H:g}, spacing {dx:g} x {dz:g}, "
                                f"{grid.dofs} unknowns")
            sol = _solve_level(problem, X, verbose, allow_continuation=(k == 0 and mms is None))
            total += sol.snes_its
            total_ksp += sol.ksp_its
            continued += [dict(c, stage=k + 1) for c in sol.continuation]
            records.append(_stage_record(sol, H, [dx, dz]))
            if not sol.converged:
                break
            prev = sol
        failed_first = not sol.converged and len(records) == n_before + 1
        if not (failed_first and depths == [g.H] and depth_mode == "auto" and g.H > 20.0
                and X0 is None and mms is None and not steps):
            break
        # The direct solve of a deep layer failed: continuation in depth from 20 d instead
        # (W = 19, H = 60 at 24 deg: the direct solve stalls, 20 -> 40 -> 60 d converges).
        if verbose:
            PETSc.Sys.Print(f"  direct solve failed ({sol.reason}); continuation in depth")
        records[-1]["abandoned"] = True
        depths = depth_steps(g.H, plan[0][1])
    if steps and sol.converged:
        sol, eps_records = _continue_local_eps(scene, sol, verbose, n_stage=len(records))
        records += eps_records
        total += sum(r["snes_its"] for r in eps_records)
        total_ksp += sum(r["ksp_its"] for r in eps_records)
    sol.levels = records
    sol.continuation = continued
    sol.snes_its_total, sol.ksp_its_total = total + warm_its, total_ksp + warm_ksp
    sol.wall_time_s = time.perf_counter() - t0
    if not sol.converged and len(records) - n_before < len(stages):
        sol.reason += f" (at stage {len(records) - n_before} of {len(stages)})"
    return sol


LINESEARCH_PLAIN_ON_REFINED = False
"""Whether the two-merit line search (``HeapFlowProblem._backtrack``) also accepts steps by the
plain norm on a stage started from a coarser or shallower solution. A cold start misses the
flowing layer by O(1), which the plain norm measures (W = 19, 1 d: 10 Newton iterations with
both merits, 32 with the scaled one alone); an interpolated start is already close there and
wrong only in the tail rows, which only the scaled merit sees: W = 142, H = 140, 0.5 d from
1 d took 23 iterations with both merits (steps accepted by the plain norm broke the tail, and
the Newton phase fell back to PTC) and 11 with the scaled merit alone."""


def _stage_record(sol: Solution, H: float, spacing: list, **extra) -> dict:
    """One entry of ``Solution.levels``: the grid, iterations and time of one solve stage."""
    return {"H": H, "spacing": spacing, "dofs": sol.grid.dofs, "snes_its": sol.snes_its,
            "ksp_its": sol.ksp_its, "ksp_per_step": _ksp_per_step(sol.history),
            "converged": sol.converged, "wall_time_s": sol.wall_time_s, **extra}


def _ksp_per_step(history: list) -> list[int]:
    """Krylov iterations of each Newton step of a stage, from the cumulative counts that the
    convergence test records (a new SNES, phase or retry starts again from 0 at it = 0)."""
    out, last = [], 0
    for h in history:
        if "ksp_its" not in h:
            continue
        if h["it"] == 0:
            last = h["ksp_its"]
            continue
        out.append(h["ksp_its"] - last)
        last = h["ksp_its"]
    return out


DEPTH_RATIO = 2.5
"""Continuation in depth ('auto') only when H >= DEPTH_RATIO H_1 (see :func:`depth_plan`)."""


def depth_plan(scene: Scene, dz: float, mode: str = "auto") -> list[float]:
    """Layer depths to solve in turn: [H] without continuation, else [H_1, 2 H_1, ..., H].

    'auto' estimates the depth of the flowing layer from the width-averaged column (0.6 of the
    wall drag, as the retry guess): z_f, where the column velocity falls to 1e-3 of its surface
    value; H_1 = max(20 d, 2 z_f). Narrow deep channels, whose flow sits on top of a static
    bulk, then start from a layer that holds the whole flow (W = 19, H = 140 and 300 at 28 deg:
    z_f = 23 d; converged in 6 Newton iterations on the last stage, where the direct solve
    stagnated in the static tail next to the stuck wall), while wide channels flowing through
    most of their depth (W = 142, H = 140: z_f = 35 to 56 d) are solved directly: their shallow
    layers are a different, harder flow. 'always': H_1 = 20 d for any H > 20 d; 'none': [H].

    >>> from ngfpetsc.scene import scene_from_dict
    >>> sc = scene_from_dict({"geometry": {"W": 19.0, "H": 140.0, "spacing": 1.0},
    ...                       "control": {"theta_deg": 28.0}})
    >>> depth_plan(sc, 1.0)
    [47.0, 94.0, 140.0]
    >>> depth_plan(sc.replace(**{"geometry.W": 142.0}), 1.0)
    [140.0]
    """
    g, m = scene.geometry, scene.material
    if mode == "none" or g.H <= 20.0:
        return [g.H]
    if mode == "always":
        return depth_steps(g.H, dz)
    drag = {"friction": 0.6 * scene.effects.mu_w, "frictionless": 0.0,
            "no_slip": m.mu_s}[scene.effects.walls] / g.W
    z = (np.arange(int(round(g.H / dz))) + 0.5) * dz
    v, _ = column_profile(z, dz, g.H, scene.theta, m, wall_drag=drag)
    below = v < 1e-3 * v[0]
    z_f = z[np.argmax(below)] if below.any() else g.H
    first = max(20.0, 2.0 * z_f)
    if g.H < DEPTH_RATIO * first:
        return [g.H]
    return depth_steps(g.H, dz, first=first)


GUESS_RETRIES = (0.6,)
"""Wall-drag factors of the column guess tried after a cold start with the full drag mu_w / W
failed (friction walls). The width-averaged drag overestimates what the walls carry where they
stick, and the column then has a flowing layer too thin: the column with 0.6 to 0.7 of the drag
matches the 2-D flow rate within 2x from W = 19 to 142 (the full drag: within 2x to 5x). Wide
channels (W = 142, H = 140 at 23 deg) converge only from such a guess, while W = 19, H = 80
converges only from the full drag, hence a retry rather than a new default."""


LOCAL_EPS_FIRST = 1e-2
"""The local law's grid levels run at this eps; the scene's eps is reached by continuation."""
LOCAL_EPS_RATIOS = (0.5, 0.71, 0.84, 0.92, 0.96)
"""eps ratios of one continuation step, tried in turn after a failed step (and kept once one
works). Halving eps moves every node within a few eps of mu_s across the smoothed kink; a
Newton step from there changes those nodes' viscosity by orders of magnitude and the merit
search cuts it to 0.1 or 0.01. W = 19, 0.125 d, 28 deg, eps 5e-3 -> 2.5e-3: 30 Newton
iterations at steps of 0.01 without converging; 5e-3 -> 4e-3: full steps, merit down 10x per
iteration."""


def _continue_local_eps(scene: Scene, sol: Solution, verbose: bool, n_stage: int):
    """Continuation of the local law from eps = ``LOCAL_EPS_FIRST`` to the scene's eps, on the
    scene's grid, each eps warm-started from the previous one; a failed step is retried from
    the last solution with the next, gentler ratio of ``LOCAL_EPS_RATIOS``. Returns the last
    solution (converged or not) and one record per attempted eps."""
    target = float(scene.effects.local_eps)
    records, eps_done, k = [], LOCAL_EPS_FIRST, 0
    while eps_done > target * (1 + 1e-9):
        eps = max(target, round(eps_done * LOCAL_EPS_RATIOS[k], 12))
        sc = scene.replace(**{"effects.local_eps": eps}) if eps != target else scene
        problem = HeapFlowProblem(sc, sol.grid)
        X = sol.X.copy()
        if verbose:
            PETSc.Sys.Print(f"  stage {n_stage + len(records) + 1}: local_eps = {eps:.4g} "
                            f"(ratio {eps / eps_done:.2f})")
        trial = _newton(problem, X, verbose, label="", phase="newton",
                        max_it=LOCAL_NEWTON_MAX_IT)
        records.append(_stage_record(trial, sc.geometry.H, [sc.geometry.dx, sc.geometry.dz],
                                     local_eps=eps))
        if trial.converged:
            sol, eps_done = trial, eps
            continue
        if k + 1 == len(LOCAL_EPS_RATIOS):
            trial.reason += f" (local_eps continuation stopped at {eps_done:.3g})"
            return trial, records
        X.destroy()
        k += 1
        if verbose:
            PETSc.Sys.Print(f"  local_eps = {eps:.4g} failed ({trial.reason}); again with the "
                            f"ratio {LOCAL_EPS_RATIOS[k]:.2f}")
    return sol, records


def _solve_level(problem: HeapFlowProblem, X: PETSc.Vec, verbose: bool,
                 allow_continuation: bool) -> Solution:
    """Solve from X; on a failed cold start retry from the ``GUESS_RETRIES`` guesses, then
    continuation in theta from a steeper (easier) angle."""
    scene = problem.scene
    t0 = time.perf_counter()
    backup = X.copy()
    sol = _globalized(problem, X, verbose)
    if not sol.converged and problem.complementarity and not problem.uses_vi \
            and scene.solver.get("complementarity", "auto") == "auto" \
            and not is_fieldsplit(scene.solver["preset"]):
        sol = _vi_fallback(problem, backup, X, sol, verbose)
    if not sol.converged and allow_continuation and scene.effects.walls == "friction":
        for factor in GUESS_RETRIES:
            if verbose:
                PETSc.Sys.Print(f"  solve failed ({sol.reason}); again from the column guess "
                                f"with {factor:g} of the wall drag")
            Xr = initial_guess(problem, drag_factor=factor, kind="column")
            retry = _globalized(problem, Xr, verbose)
            retry.snes_its += sol.snes_its
            retry.ksp_its += sol.ksp_its
            retry.phases = sol.phases + retry.phases
            retry.history = sol.history + retry.history
            sol = retry
            if sol.converged:
                Xr.copy(X)
                sol.X = X
                Xr.destroy()
                break
            Xr.destroy()
            sol.X = X
    mode = _opt("-ngf_continuation", scene.solver["continuation"], str)
    if not sol.converged and allow_continuation and mode == "auto":
        if verbose:
            PETSc.Sys.Print(f"  direct solve failed ({sol.reason}); continuation in theta")
        sol = _continue_theta(scene, problem, verbose, first=sol)
    backup.destroy()
    sol.wall_time_s = time.perf_counter() - t0
    return sol


def _vi_fallback(problem: HeapFlowProblem, start: PETSc.Vec, X: PETSc.Vec, failed: Solution,
                 verbose: bool) -> Solution:
    """The same stage again from ``start`` with SNESVI (RSLS) and the row-scaled merit alone.

    The default, semismooth wall rows with the two-merit line search, is the faster pair
    (fixed sparsity; W = 19 at 1 d in 10 Newton iterations instead of 32), but on a wall that
    sticks almost everywhere (mu_w = 1, W = 19, 0.25 d) it stalls where the active-set method
    with the scaled merit converges. Same discrete solution either way (tested)."""
    if verbose:
        PETSc.Sys.Print(f"  solve failed ({failed.reason}); again with SNESVI and the "
                        "row-scaled merit")
    vi = HeapFlowProblem(problem.scene.replace(**{"solver.complementarity": "vi"}), problem.grid,
                         accept_plain=False)
    Xv = start.copy()
    sol = _globalized(vi, Xv, verbose, label="[vi] ")
    sol.snes_its += failed.snes_its
    sol.ksp_its += failed.ksp_its
    sol.phases = failed.phases + sol.phases
    sol.history = failed.history + sol.history
    sol.scene = problem.scene
    if sol.converged:
        Xv.copy(X)
    Xv.destroy()
    sol.X = X
    return sol if sol.converged else _keep_reason(failed, sol)


def _keep_reason(failed: Solution, retry: Solution) -> Solution:
    """A failed retry reports the first attempt's state, with the iterations of both."""
    failed.snes_its, failed.ksp_its = retry.snes_its, retry.ksp_its
    failed.phases, failed.history = retry.phases, retry.history
    return failed


def _continue_theta(scene: Scene, problem: HeapFlowProblem, verbose: bool, first: Solution,
                    max_steps: int = 40) -> Solution:
    """Natural-parameter continuation in theta, from a steeper angle down (or up) to the target.

    Near the onset of flow the flowing solution sits close to a bifurcation and Newton's basin
    shrinks; steeper flows converge from the column guess in a few steps. Start at
    theta_target + 4 deg (capped below tan(theta) = mu_2), warm-start every step from the last
    converged one, double the step after a success and halve it after a failure.
    """
    target = scene.theta_deg
    m = scene.material
    top = math.degrees(math.atan(m.mu_s + 0.8 * (m.mu_2 - m.mu_s)))
    start = min(target + 4.0, top) if target < top else max(target - 4.0, 0.5 * target)
    its, kits, steps = first.snes_its, first.ksp_its, []
    theta, X, last = start, None, None
    step = target - start
    while len(steps) < max_steps:
        sub = scene.replace(**{"control.theta_deg": theta})
        pb = HeapFlowProblem(sub, problem.grid, mms=None)
        Xt = X.copy() if X is not None else initial_guess(pb)
        sol = _globalized(pb, Xt, verbose, label=f"[theta={theta:.4g}] ")
        its += sol.snes_its
        kits += sol.ksp_its
        steps.append({"theta_deg": theta, "converged": sol.converged, "its": sol.snes_its})
        if sol.converged:
            if X is not None:
                X.destroy()
            X, last = Xt, sol
            if theta == target:
                break
            step = math.copysign(min(abs(2 * step), abs(target - theta)), target - theta) \
                if len(steps) > 1 else target - theta
            theta = target if abs(target - theta) <= abs(step) else theta + step
        else:
            Xt.destroy()
            if last is None:
                break           # even the steep start failed
            step *= 0.5
            if abs(step) < 1e-3:
                break
            theta = last.scene.theta_deg + step
    if last is None or last.scene.theta_deg != target:
        first.continuation, first.snes_its, first.ksp_its = steps, its, kits
        return first
    last.problem = HeapFlowProblem(scene, problem.grid)
    last.scene = scene
    last.snes_its, last.ksp_its, last.continuation = its, kits, steps
    return last


def failure_message(sol: Solution) -> str:
    """Why a solve did not converge: where the worst row sits, the likely cause, what to try.

    Collective (every rank must call it)."""
    msg = (f"the steady solve did not converge ({sol.reason} after {sol.snes_its} Newton "
           f"iterations, pointwise residual {sol.pointwise_error:.2e})")
    if sol.factor_error:      # a linear-algebra failure, not the discretisation's
        return (f"{msg}: {sol.factor_error}, also with -mat_mumps_icntl_14 "
                f"{MUMPS_WORKSPACE_RETRIES[-1]}; try a larger -mat_mumps_icntl_14, another "
                "rank count, or solver.preset = 'mg'")
    if sol.problem is not None and sol.X is not None:
        w = sol.problem.worst_row(sol.X)
        if w:
            where = "outside the physical domain" if not math.isfinite(w["error"]) else \
                f"pointwise error {w['error']:.2g}"
            msg += (f"; worst row: {w['field']} at x = {w['x']:.3g} d, z = {w['z']:.3g} d "
                    f"({where}, mu/mu_2 = {w['mu_over_mu2']:.3g}, g = {w['g']:.2g})")
    sc = sol.scene
    hints = []
    h = max(sc.geometry.dx, sc.geometry.dz)
    if sc.effects.rheology == "nonlocal" and 0 < 2.0 * sc.material.A < h:
        hints.append(f"the spacing {h:g} d is coarser than twice the non-local length A d = "
                     f"{sc.material.A:g} d, so the fluidity's boundary layers (width about A d) "
                     "fall inside one cell: refine, or for A -> 0 use rheology = 'local'")
    if sc.effects.rheology == "local" and "local_eps continuation stopped" in sol.reason:
        hints.append("the continuation of the regularised local law in eps stalled even at the "
                     "gentlest ratio (docs/numerics.md, 'The local law'): a larger "
                     "effects.local_eps, whose error is O(eps^2), or a coarser grid")
    if sc.effects.walls == "no_slip":
        hints.append("no-slip walls carry a shear band of width about A d and a corner "
                     "singularity at the free surface (docs/robustness.md): a known hard case")
    if not hints:
        hints.append("try -ngf_precheck_monitor -snes_linesearch_monitor, or -ngf_max_it")
    return msg + ". " + "; ".join(hints)
