"""One nonlinear solve: a PETSc SNES run from a start X on one problem, in one phase.

* ``phase = "newton"``: Newton with PETSc's ``basic`` line search behind the pre-check
  ``linesearch.MeritLineSearch`` (steps kept inside g > 0, mu < mu_2, then the merit
  backtracking). Stopped early (DIVERGED_LINE_SEARCH) by :class:`ConvergenceTest` when the
  search keeps choosing steps no longer than ``STALL_STEP``, its first ``DAMPED_START`` steps
  were all shorter than ``DAMPED_STEP``, or the row-scaled residual has not halved in
  ``STALL_WINDOW`` iterations.
* ``phase = "ptc"``: pseudo-transient continuation (``ngfpetsc.pseudo_transient``), full steps
  inside the physical domain; stopped when the scaled residual has not halved in
  ``PTC_STALL_WINDOW`` iterations (with the pseudo-time term on the fluidity rows alone, also
  when it is still above its start's after ``FLUIDITY_PTC_HOPELESS``).
* Convergence is judged row by row: max_i |F_i| / (sum of |terms| of row i) < pointwise_rtol,
  so rows of the creeping tail, 30 decades below the surface rows, converge relative to their
  own size.
* Friction walls with ``solver.complementarity = "vi"``: ``vinewtonrsls`` with the bound
  v_wall >= 0, and no DM on the SNES (SNESVI's reduced-space method rewires the DM it is
  given, docs/numerics.md); every other scene plain ``newtonls`` with the DMDA on the SNES,
  from which the multigrid preset takes its grid. The field split gets its index sets from
  :func:`_name_fields`.
* Each run has an options prefix (:class:`Run`, ``options.ROLE_PREFIXES``): ``coarse_`` for
  the stages before the scene's grid, ``continuation_`` and ``warm_`` for those solves, none
  for the scene's own grid; the unprefixed options apply to every run.
* A MUMPS factorisation that ran out of workspace is retried with more
  (``MUMPS_WORKSPACE_RETRIES``).
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

from petsc4py import PETSc

from . import interrupt, parallel
from .config import OptionError, SolverConfig
from .grid import Grid
from .linesearch import MeritLineSearch
from .multigrid import (COARSE_FACTOR_PREFIX, DEEP_TAIL_RESIDUAL_CHECK, ScaledResidualCheck,
                        factorise_instead, install_residual_check)
from .options import BASE, OptionsScope, dmda_coarsening_ok, preset
from .presets import reduced_space_ok
from .problem import HeapFlowProblem
from .pseudo_transient import DEEP_TAIL_RULE, SER, shifted_jacobian
from .solution import Solution, SolveLog, reason_name

STALL_STEP = 1e-3
"""A merit line search that keeps choosing steps this short or shorter has stalled. "Or
equal" with a margin for rounding: the search's reductions by 0.1 land on 1.0000000000000002e-3,
and a Newton phase of the local law (W = 19, 0.25 d, eps = 1e-2) took 22 steps of exactly that
length before another rule stopped it."""
STALL_COUNT = 4
STALL_WINDOW = 10   # ... and so has a Newton phase whose scaled residual fell less than 2x in 10
DAMPED_START, DAMPED_STEP = 3, 1e-2
"""A Newton phase whose first DAMPED_START steps were all cut below DAMPED_STEP gives way to
PTC at once: on the cold W = 142, H = 140, 23.7 deg start (1 d) its steps were 0.006 to 5e-5
for the 10 iterations the other stall rules allowed, and PTC from the same start converged
(``runs/bench/early_stops.py``)."""
PTC_STALL_WINDOW = 60   # a PTC phase whose scaled residual fell less than 2x in 60 iterations
FLUIDITY_PTC_HOPELESS = 10
"""... and a PTC phase on the fluidity rows alone (``SER.rows``), which comes before other
fallbacks, stops after this many iterations if its scaled residual is still above its start's:
where it fails it fails at once (mu_w = 1, W = 19, 0.25 d: the pointwise error jumped to 31 and
stayed there for 60 iterations), where it works it may still crawl for a while (W = 142,
H = 140, 21.70 deg, 0.5 d: pointwise 0.74 -> 0.04 in 4 iterations, then 2 % per iteration; a
10-iteration halving window stopped it there, and SNESVI then took 36 s more)."""
DIVERGENCE_FACTOR = 1e8
"""A phase whose |F| grows this many times over its first value has diverged (PETSc's own
``-snes_divergence_tolerance`` rule, which a custom convergence test does not get): no-slip
walls at 0.25 d, whose extended iterates may cross mu_2, took PTC from |F| = 0.6 to 1e19 in 2
steps and on to an overflow, DIVERGED_FNORM_NAN; now the phase ends at the first step past the
factor, DIVERGED_DTOL, and the fallbacks start from a finite state."""
LOCAL_STALL_WINDOW = 30
"""The local law's Newton phase (g eliminated) is allowed 30 iterations to halve its residual:
each step moves the yield surface only by about eps, and at eps <= 3e-4 on 0.125 d the merit
search takes steps of 0.1 for 20 to 40 iterations before the quadratic phase."""
PTC_DTAU0 = 10.0
LOCAL_PTC_DTAU0 = 0.1
"""First pseudo-time step of the local law's PTC phase: W = 19, 0.125 d, eps = 1e-2 converges
in 60 PTC iterations from 0.1 and diverges (v of -1e3) from 1 and from 10."""

FINAL_STEP_WINDOW = 3.0
"""A step from a pointwise error e <= FINAL_STEP_WINDOW sqrt(tol) may end the solve. Near the
solution Newton's error falls like e_{k+1} <= eta e_k + C e_k^2 (eta: the linear solve's
relative tolerance); the last steps measured C = 0.1 to 0.25 (W = 19, 0.125 d: 3.9e-5 -> 1.8e-10
with GMRES to 1e-7; W = 142, 0.5 d: 7.4e-5 -> 1.27e-9), so from e > 3 sqrt(tol) a step lands
below tol only if C < 0.11. Such a step solves to eta = s tol / e (``-ngf_final_step_safety``)
when that is tighter than the preset's fixed eta, which would leave e_{k+1} near eta e_k,
above tol, and cost a whole Newton step more for the last decades. PTC phases apply the rule
too: there a step from within the window is one whose dtau has grown large, close to Newton's
(:class:`FinalStepTolerance`; ``runs/bench/final_step.py`` compares windows of 10, 3 and 2)."""

MUMPS_WORKSPACE_ERRORS = {-8, -9, -11, -12, -14, -15, -17, -20}
"""INFOG(1) values of a MUMPS factorisation whose working space was estimated too small
(numerical pivoting added fill: W = 30, H = 30, 0.25 d on 3 ranks stopped with -8)."""
MUMPS_WORKSPACE_RETRIES = (100, 400)   # -mat_mumps_icntl_14: percent added to the estimate


@dataclass(frozen=True)
class Run:
    """What one SNES run is, apart from the equations and the start.

    ``phase``: "newton" (merit line search) or "ptc"; ``max_it``: its iteration limit
    (default ``config.max_it``); ``dtau0``: PTC's first step (default ``config.ptc_dtau0``,
    else ``PTC_DTAU0``, ``LOCAL_PTC_DTAU0`` for the local law); ``label``: the progress lines'
    tag; ``prefix``: the options prefix of the run's role (``options.ROLE_PREFIXES``);
    ``accept_plain``: whether the merit search may accept a step by the plain norm
    (``MeritLineSearch``; never with ``-ngf_linesearch scaled``); ``pointwise_rtol``: the
    run's convergence tolerance (default ``config.pointwise_rtol``; looser for a stage that
    only starts another, ``solver.intermediate_rtol``); ``interpolated``: the start is a
    coarser grid's solution interpolated to this one (``Strategy.solve_level`` then runs
    ``Strategy._interpolated_start``); ``ptc_rows``: the rows with PTC's pseudo-time term
    (``pseudo_transient.SER.rows``); ``column_start``: the start is the column guess on
    friction walls (``Strategy.globalized`` then begins with PTC); ``deep_tail``: that guess's
    tail reaches its floor, and the PTC phases take ``pseudo_transient.DEEP_TAIL_RULE``."""
    phase: str = "newton"
    max_it: int | None = None
    dtau0: float | None = None
    label: str = ""
    prefix: str = ""
    accept_plain: bool = True
    pointwise_rtol: float | None = None
    interpolated: bool = False
    ptc_rows: str = "all"
    column_start: bool = False
    deep_tail: bool = False


def newton(problem: HeapFlowProblem, X: PETSc.Vec, config: SolverConfig, verbose: bool,
           run: Run = Run()) -> Solution:
    """One SNES run from X (updated in place), again from the same start with more MUMPS
    working space (``MUMPS_WORKSPACE_RETRIES``) when a factorisation ran out of it."""
    start = X.copy()
    sol = _solve_once(problem, X, config, verbose, run)
    for pct in MUMPS_WORKSPACE_RETRIES:
        if sol.converged or sol.factor_code not in MUMPS_WORKSPACE_ERRORS:
            break
        if verbose:
            PETSc.Sys.Print(f"  {run.label}{sol.factor_error}; "
                            f"again with -mat_mumps_icntl_14 {pct}")
        start.copy(X)
        its, kits = sol.snes_its, sol.ksp_its
        sol = _solve_once(problem, X, config, verbose, run,
                          extra={"mat_mumps_icntl_14": pct,
                                 f"gmg_{COARSE_FACTOR_PREFIX}mat_mumps_icntl_14": pct})
        sol.log.snes_its += its
        sol.log.ksp_its += kits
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
        if pc.getType() == PETSc.PC.Type.PYTHON:        # multigrid.ReplicatedLU
            pc = getattr(pc.getPythonContext(), "lu", None)
            if pc is None:
                return 0
    try:
        if pc.getType() != PETSc.PC.Type.LU or pc.getFactorSolverType() != "mumps":
            return 0
        return int(pc.getFactorMatrix().getMumpsInfog(1))
    except PETSc.Error:
        return 0


def linear_solver_options(problem: HeapFlowProblem, prefix: str = "") -> dict:
    """The preset's PETSc options for this problem. The multigrid preset gives way to LU where
    it cannot serve: under SNESVI (its reduced-space matrices are not on the multigrid's grid),
    on grids it would factorise anyway (at most ``-pc_gmg_direct_points`` points: LU without
    GMRES around it), and for the local law, whose eps continuation needs exact Newton steps
    (with GMRES to 1e-4, also to 1e-10, it stopped at eps = 0.0092 on W = 19, 0.125 d)."""
    sc, gr = problem.scene, problem.grid
    name = sc.solver["preset"]
    if not reduced_space_ok(name) and (problem.uses_vi or problem.eliminate_g
                                       or factorise_instead(gr.da, sc.solver["options"],
                                                            prefix)):
        name = "lu"
    chosen = dict(preset(name))
    if "fieldsplit_g_pc_telescope_reduction_factor" in chosen:   # gather onto one rank
        chosen["fieldsplit_g_pc_telescope_reduction_factor"] = gr.da.getComm().getSize()
    return chosen


def _solve_once(problem: HeapFlowProblem, X: PETSc.Vec, config: SolverConfig, verbose: bool,
                run: Run, extra: dict | None = None) -> Solution:
    """One SNES run from X; ``extra``: options over the preset's."""
    sc, gr = problem.scene, problem.grid
    defaults = dict(BASE, snes_type="vinewtonrsls" if problem.uses_vi else "newtonls",
                    snes_max_it=config.max_it if run.max_it is None else run.max_it)
    ptc = _pseudo_time(problem, config, run) if run.phase == "ptc" else None
    step = MeritLineSearch(problem, merit=run.phase == "newton" and config.linesearch != "none",
                           accept_plain=run.accept_plain and config.linesearch != "scaled",
                           monitor=config.precheck_monitor,
                           fluidity_step=config.fluidity_step if run.phase == "newton" else "log",
                           pseudo_time=ptc)
    label = run.label
    # (the Krylov stop's check where its spike was found: multigrid.DEEP_TAIL_RESIDUAL_CHECK)
    stop_check = ({"pc_gmg_residual_check": DEEP_TAIL_RESIDUAL_CHECK} if ptc and run.deep_tail
                  else {})
    with OptionsScope(defaults, linear_solver_options(problem, run.prefix), stop_check, extra or {},
                      sc.solver["options"], prefix=run.prefix) as scope:
        # (the phase's time includes its matrix: the pattern's is built from an assembly)
        t0 = time.perf_counter()
        snes, F, J = _make_snes(problem, step, ptc, X, run.prefix)
        check = install_residual_check(snes.getKSP())
        tol = config.pointwise_rtol if run.pointwise_rtol is None else run.pointwise_rtol
        test = ConvergenceTest(problem, step, tol, snes.getTolerances()[3],
                               ptc, label + ("[ptc] " if ptc else ""), verbose,
                               FinalStepTolerance(snes, tol, config.final_step_safety))
        snes.setConvergenceTest(test)
        if problem.eliminate_g:
            problem.eliminate_fluidity(X)
        snes.solve(None, X)
        interrupt.check(snes.getComm())
        wall = time.perf_counter() - t0
        code = _snap_to_bound(problem, X, snes.getConvergedReason(), test.history, tol)
        history = test.history
        log = SolveLog(snes_its=snes.getIterationNumber(),
                       ksp_its=snes.getLinearSolveIterations(), wall_time_s=wall,
                       history=history,
                       phases=[_phase_record(problem, run, ptc, check,
                                             snes.getIterationNumber(), code, wall)])
        sol = Solution(scene=sc, grid=gr, X=X, problem=problem, converged=code > 0,
                       reason=reason_name(code),
                       pointwise_error=history[-1]["pointwise"] if history else math.inf,
                       options=scope.in_force(),
                       # (the same on every rank: the retry that reads it is collective)
                       factor_code=parallel.smallest(gr.da.getComm(),
                                                     factor_code(snes.getKSP().getPC()))
                       if code < 0 else 0,
                       log=log)
        for obj in (snes, F, J):
            obj.destroy()
    return sol


def _pseudo_time(problem: HeapFlowProblem, config: SolverConfig, run: Run) -> SER:
    """The SER controller of a PTC phase: the configuration's rule, or
    ``pseudo_transient.DEEP_TAIL_RULE`` for a deep-tail start (``Run.deep_tail``)."""
    dtau0 = run.dtau0
    if dtau0 is None:
        dtau0 = config.ptc_dtau0 if config.ptc_dtau0 is not None else \
            (LOCAL_PTC_DTAU0 if problem.eliminate_g else PTC_DTAU0)
    rule = {name: getattr(config, name) for name in DEEP_TAIL_RULE}
    if run.deep_tail:
        rule.update(DEEP_TAIL_RULE)
    rule = {name: math.inf if value is None else value for name, value in rule.items()}
    return SER(dtau=dtau0, power=rule["ptc_power"], rows=run.ptc_rows,
               max_growth=rule["ptc_max_growth"], late_dtau=rule["ptc_late_dtau"],
               late_max_growth=rule["ptc_late_max_growth"],
               late_min_growth=config.ptc_late_min_growth or 0.0,
               linear_step_dtau=rule["ptc_linear_step_dtau"])


def _phase_record(problem: HeapFlowProblem, run: Run, ptc: SER | None,
                  check: ScaledResidualCheck | None, its: int, code: int, wall: float) -> dict:
    """One entry of ``Solution.phases``: what ran (Newton or PTC, on which rows, with SNESVI's
    wall bounds or the semismooth rows, from which step a PTC phase moved the fluidity
    linearly, the Krylov stop's check if installed), its iterations, outcome and time."""
    rec = {"phase": run.phase, "its": its, "converged": code > 0, "reason": reason_name(code),
           "wall_time_s": round(wall, 4)}
    if check is not None:
        rec["residual_check"] = check.bound
    if ptc is not None:
        rec["ptc_rows"] = run.ptc_rows
        if run.deep_tail:
            rec["ptc_rule"] = "deep_tail"
        if ptc.linear_from is not None and ptc.linear_from < its:
            rec["linear_step_from"] = ptc.linear_from + 1     # (steps counted from 1)
    if problem.uses_vi:
        rec["walls"] = "snesvi"
    return rec


def _make_snes(problem: HeapFlowProblem, step: MeritLineSearch, ptc: SER | None,
               X: PETSc.Vec, prefix: str = ""):
    """The SNES of one run, configured from the options database in force (under
    ``prefix``): the problem's residual, its Jacobian (with PTC's pseudo-time shift in a PTC
    phase), ``step`` as the line search's pre-check."""
    gr = problem.grid
    snes = PETSc.SNES().create(comm=gr.da.getComm())
    if prefix:      # (an empty prefix would print as "Linear  solve converged")
        snes.setOptionsPrefix(prefix)
    if not problem.uses_vi:
        # the DMDA on the SNES (the multigrid preconditioner takes its grid from it); not
        # under SNESVI, whose reduced-space method rewires the DM it is given to reduced-size
        # vectors (docs/numerics.md)
        snes.setDM(gr.da)
    F = gr.da.createGlobalVec()
    # a direct solve factorises the equations' own pattern, and so does a Newton phase; a PTC
    # phase of an iterative solve gets the DMDA's box (docs/numerics.md, "Which matrix").
    # (Read from the options in force, before setFromOptions: -snes_fd and -snes_fd_color
    # install their Jacobian there, which a later setJacobian would replace.)
    direct = PETSc.Options(prefix).getString("pc_type", "") in ("lu", "cholesky")
    J = problem.pattern_matrix(X) if direct or ptc is None else gr.da.createMatrix()
    snes.setFunction(problem.residual, F)
    snes.setJacobian(shifted_jacobian(problem.jacobian, ptc) if ptc else problem.jacobian, J)
    snes.setFromOptions()
    _refuse_grid_options(snes, gr)
    _name_fields(snes, gr)
    if snes.getType().startswith("vi"):
        lo, hi = problem.bounds()
        snes.setVariableBounds(lo, hi)
    elif problem.uses_vi:
        raise OptionError(
            f"-snes_type {snes.getType()}: solver.complementarity = 'vi' needs a "
            "variational-inequality SNES (vinewtonrsls, vinewtonssls); "
            f"{snes.getType()} would drop the wall bound v >= 0. Leave -snes_type out, or "
            "use solver.complementarity = 'semismooth'")
    snes.setLineSearchPreCheck(step.precheck)
    return snes, F, J


def _refuse_grid_options(snes: PETSc.SNES, grid: Grid):
    """Options that would build the solve on other grids than the problem's, refused with the
    reason: PETSc's grid sequencing (the residual is built for one grid) and ``-pc_type mg``
    with more levels than the DMDA's own coarsening admits (its Q1 interpolation needs
    (n - 1) divisible by 2 on every level, which the cell-centred depth rows rarely give)."""
    opts = PETSc.Options(snes.getOptionsPrefix())
    if opts.getInt("snes_grid_sequence", 0) > 0:
        raise OptionError("-snes_grid_sequence: the residual of a scene is built for one grid, "
                          "so PETSc's refinement cannot re-create it; ngfpetsc sequences its "
                          "own grids (solver.grid_sequence, on by default)")
    pc = snes.getKSP().getPC()
    levels = opts.getInt("pc_mg_levels", 1)
    sizes = grid.da.getSizes()
    if pc.getType() == PETSc.PC.Type.MG and not dmda_coarsening_ok(sizes, levels):
        raise OptionError(
            f"-pc_type mg -pc_mg_levels {levels}: the DMDA's interpolation needs (n - 1) "
            f"divisible by 2 on every level and the grid has {sizes[0]} x {sizes[1]} "
            "points; the mg preset (solver.preset = 'mg', the default) is PCMG with "
            "ngfpetsc's own interpolation, every PCMG option under -gmg_ (e.g. "
            "-gmg_pc_mg_cycle_type w, -gmg_mg_levels_ksp_max_it 2)")


def _name_fields(snes: PETSc.SNES, grid: Grid):
    """Give a fieldsplit PC its two fields by index set (the SNES has no DM)."""
    pc = snes.getKSP().getPC()
    if pc.getType() != PETSc.PC.Type.FIELDSPLIT:
        return
    start, end = snes.getFunction()[0].getOwnershipRange()
    comm = grid.da.getComm()
    isv = PETSc.IS().createStride((end - start) // 2, first=start, step=2, comm=comm)
    isg = PETSc.IS().createStride((end - start) // 2, first=start + 1, step=2, comm=comm)
    pc.setFieldSplitIS(("v", isv), ("g", isg))


def short_step(alpha: float) -> bool:
    """Whether a step length counts as stalled: ``STALL_STEP`` or shorter, with a margin for
    rounding.

    >>> short_step(0.1 * 0.1 * 0.1), short_step(2e-3)      # 0.1**3 = 1.0000000000000002e-3
    (True, False)
    """
    return alpha <= STALL_STEP * (1.0 + 1e-9)


class FinalStepTolerance:
    """The Krylov solve's relative tolerance for the next Newton step: the one in force
    (the preset's ``ksp_rtol`` or the user's), tightened to ``safety tol / e`` for a step from
    a pointwise error ``e <= FINAL_STEP_WINDOW sqrt(tol)``, which can end the solve. Left alone
    for ``safety = 0``, under PETSc's Eisenstat-Walker rule (``-snes_ksp_ew``) and with
    ``-ksp_type preonly`` (a direct solve)."""

    def __init__(self, snes: PETSc.SNES, tol: float, safety: float):
        # (no reference to the KSP is kept: it would outlive the SNES's destroy with its
        # preconditioner, 19 MB more at the peak of W = 142, H = 140, 0.5 d)
        ksp = snes.getKSP()
        self.tol, self.safety, self.rtol = tol, safety, ksp.getTolerances()[0]
        self.active = safety > 0 and not snes.getUseEW() \
            and ksp.getType() != PETSc.KSP.Type.PREONLY

    def update(self, snes: PETSc.SNES, err: float) -> None:
        """Set the tolerance of ``snes``'s next linear solve, from a state of pointwise error
        ``err``."""
        if not self.active:
            return
        rtol = self.rtol
        if err <= FINAL_STEP_WINDOW * math.sqrt(self.tol):
            rtol = min(rtol, self.safety * self.tol / err)
        snes.getKSP().setTolerances(rtol=rtol)


class ConvergenceTest:
    """SNES convergence test: the pointwise criterion, the stall rules, PTC's step update.

    Records one ``history`` entry per iteration: it, |F|, the pointwise error, the row-scaled
    norm, the cumulative Krylov iterations (and PTC's dtau)."""

    def __init__(self, problem: HeapFlowProblem, step: MeritLineSearch, tol: float, max_it: int,
                 ptc: SER | None, label: str, verbose: bool,
                 linear_tolerance: FinalStepTolerance | None = None):
        self.problem, self.step, self.tol, self.max_it, self.ptc = problem, step, tol, max_it, ptc
        self.linear_tolerance = linear_tolerance
        self.label, self.verbose = label, verbose
        self.window = LOCAL_STALL_WINDOW if problem.eliminate_g else STALL_WINDOW
        self.history: list = []
        self.short_steps = 0
        self.steps: list = []

    def __call__(self, snes, it, norms):
        R = PETSc.SNES.ConvergedReason
        if interrupt.requested(snes.getComm()):
            return R.DIVERGED_FUNCTION_DOMAIN          # see interrupt.check
        fnorm = norms[2]
        if not math.isfinite(fnorm):
            return R.DIVERGED_FNORM_NAN
        ptc = self.ptc
        if self.history and fnorm > DIVERGENCE_FACTOR * self.history[0]["fnorm"]:
            return R.DIVERGED_DTOL
        err, scaled_norm = self.problem.residual_measures(snes.getSolution())
        entry = {"it": it, "fnorm": fnorm, "pointwise": err, "scaled_norm": scaled_norm,
                 "ksp_its": snes.getLinearSolveIterations()}   # cumulative
        if ptc:
            entry["dtau"] = ptc.dtau
            ptc.update(scaled_norm)          # the next Jacobian's shift is 1 / the new dtau
        self.history.append(entry)
        if self.verbose:
            extra = f"  dtau {entry['dtau']:8.2e}" if ptc else ""
            PETSc.Sys.Print(f"  {self.label}newton {it:3d}  |F| {fnorm:9.3e}  "
                            f"pointwise {err:9.3e}{extra}")
        if err < self.tol:
            return R.CONVERGED_FNORM_RELATIVE
        if it >= self.max_it:
            return R.DIVERGED_MAX_IT
        if ptc and (self._not_halved(PTC_STALL_WINDOW) or (
                ptc.rows == "fluidity" and it >= FLUIDITY_PTC_HOPELESS
                and scaled_norm > self.history[0]["scaled_norm"])):
            return R.DIVERGED_LINE_SEARCH
        if it > 0 and self.step.last_step == 0.0:
            # no trial point had a finite merit (or, without the merit, a finite residual)
            return R.DIVERGED_LINE_SEARCH
        if it > 0 and self.step.merit:
            self.steps.append(self.step.last_step)
            self.short_steps = self.short_steps + 1 if short_step(self.step.last_step) else 0
            hopeless = it == DAMPED_START and max(self.steps) < DAMPED_STEP
            if hopeless or self.short_steps >= STALL_COUNT or self._not_halved(self.window):
                return R.DIVERGED_LINE_SEARCH
        if self.linear_tolerance is not None:
            self.linear_tolerance.update(snes, err)
        return R.ITERATING

    def _not_halved(self, window: int) -> bool:
        """Whether the scaled residual fell less than 2x over the last ``window`` iterations."""
        h = self.history
        return h[-1]["it"] >= window and h[-1]["scaled_norm"] > 0.5 * h[-1 - window]["scaled_norm"]


def _snap_to_bound(problem: HeapFlowProblem, X: PETSc.Vec, code: int, history: list,
                   tol: float) -> int:
    """Put converged wall nodes on the bound v >= 0 and re-check: RSLS freezes wall nodes
    within 1e-8 of the bound, and the semismooth rows meet v >= 0 only to the linear solver's
    accuracy (-1e-177 after an inexact Krylov solve). Returns the (possibly revoked) reason."""
    if code > 0 and problem.complementarity and problem.snap_to_bound(X):
        history.append({"it": history[-1]["it"] if history else 0, "fnorm": math.nan,
                        "pointwise": problem.pointwise_error(X), "snapped": True})
        if history[-1]["pointwise"] >= tol:
            return PETSc.SNES.ConvergedReason.DIVERGED_LINE_SEARCH
    return code
