"""How one stage of a solve reaches a solution: globalisation, retries and continuations.

:class:`Strategy` owns the frozen :class:`~ngfpetsc.config.SolverConfig` and the nonlinear
solve it calls (``newton``, by default :func:`ngfpetsc.newton.newton`; tests inject their own).
For one problem on one grid it runs, in this order, until one converges:

1. :meth:`Strategy.globalized`: Newton with the merit line search, then pseudo-transient
   continuation from the same start (``solver.globalization = "auto"``; from the column guess
   on friction walls PTC alone, :data:`COLUMN_START_PTC`);
2. friction walls with semismooth rows: the same stage with SNESVI (:meth:`Strategy.vi_fallback`)
   (on a stage started from an interpolated solution: Newton, PTC of the fluidity alone,
   SNESVI, then PTC on every row, :meth:`Strategy._interpolated_start`);
3. a cold start on friction walls: the column guess with other wall drags (``GUESS_RETRIES``);
4. continuation in theta from a steeper angle (:meth:`Strategy.continue_theta`).

The local law's continuation in eps (:meth:`Strategy.continue_local_eps`) runs after the grid
levels, on the scene's grid.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

from petsc4py import PETSc

from . import newton as newton_module
from .config import SolverConfig
from .guess import initial_guess
from .newton import Run
from .options import ROLE_PREFIXES
from .presets import is_fieldsplit
from .pseudo_transient import SER
from .problem import HeapFlowProblem
from .scene import Scene
from .wall_laws import kind_of
from .solution import Solution, stage_record

NEWTON_PHASE_MAX_IT = 40
LOCAL_NEWTON_MAX_IT = 80
WARM_MAX_IT = 60
"""Iterations of a warm start's PTC phase (its first step: ``-ngf_warm_ptc_dtau0``, 1000)."""
WARM_REFERENCE_ERROR = 1e-2
"""The start's pointwise error for which a warm start's first pseudo-time step is
``-ngf_warm_ptc_dtau0``; a closer start begins with a step longer in proportion (the SER rule's
dtau ~ 1 / residual, ``Strategy.warm_start``)."""
GUESS_RETRIES = (1.0, 0.6)
"""Wall-drag factors of the column guess tried after a cold start from the centre-drag column
(``column.centre_drag_factor``) failed (friction walls): the full width-averaged drag
mu_w / W, the guess of earlier versions, then 0.6 of it."""
COLUMN_START_PTC = True
"""A cold start from the column guess on friction walls (the non-local law) is solved by PTC
from its first step. The guess misses the 2-D stress field by O(1) wherever the flow is not
x-invariant; on every wide channel measured the merit-search Newton phase stalled within 3 to
11 steps before handing over to PTC from the same start, while on narrow ones, where it
converges, PTC takes 1 to 4 steps more (cold 1 d level, one-off: W = 142, H = 140, 24 deg
31 -> 28, W = 200, H = 60 40 -> 30, W = 71 21 -> 14, W = 19, H = 80 34 -> 23, W = 10, 22 deg
33 -> 18; W = 19, H = 20, 28 deg 9 -> 10, W = 40 10 -> 13; runs/bench/results/cold_start.md
measures the result)."""
LOCAL_EPS_FIRST = 1e-2
"""The local law's grid levels run at this eps; the scene's eps is reached by continuation."""
LOCAL_EPS_RATIOS = (0.5, 0.71, 0.84, 0.92, 0.96)
"""eps ratios of one continuation step, tried in turn after a failed step (and kept once one
works). Halving eps moves every node within a few eps of mu_s across the smoothed kink; a
Newton step from there changes those nodes' viscosity by orders of magnitude and the merit
search cuts it to 0.1 or 0.01. W = 19, 0.125 d, 28 deg, eps 5e-3 -> 2.5e-3: 30 Newton
iterations at steps of 0.01 without converging; 5e-3 -> 4e-3: full steps, merit down 10x per
iteration."""
THETA_START_OFFSET = 4.0   # theta continuation starts this many degrees steeper
THETA_START_CAP = 0.8
"""... but at most at tan(theta) = mu_s + THETA_START_CAP (mu_2 - mu_s): a start for a solve
that failed, where the column guess converges in few steps. Not the steepest angle flow-rate
control searches (``flow_control.STEEPEST_SHARE``, 0.9): that one bounds where a target Q*
may lie, this one where a failed solve is restarted."""
THETA_MAX_STEPS = 40


def _absorb(sol: Solution, earlier: Solution) -> Solution:
    """``sol`` with the iterations, phases and history of the ``earlier`` attempt prepended
    (to its log, ``SolveLog.absorb``)."""
    sol.log.absorb(earlier.log)
    return sol


class Strategy:
    """The solution strategy of one solve (see the module docstring)."""

    def __init__(self, config: SolverConfig, newton=newton_module.newton,
                 replace_terms: dict | None = None):
        """``newton``: the nonlinear solve of one phase (tests inject their own);
        ``replace_terms``: terms put in place of the scene's by name in every problem of
        the solve (``HeapFlowProblem``'s argument: a study's experiment)."""
        self.config = config
        self.newton = newton
        self.replace_terms = replace_terms

    def problem(self, scene: Scene, grid, mms=None, snesvi: bool = False) -> HeapFlowProblem:
        """The discrete equations of ``scene`` on ``grid``, solved as this configuration says:
        its g elimination (the local law), its wall treatment (``solver.complementarity``;
        ``snesvi``: SNESVI whatever it says, the fallback) and its iterate rule."""
        cfg = self.config
        treatment = "vi" if snesvi or cfg.complementarity == "vi" else "semismooth"
        return HeapFlowProblem(scene, grid, mms=mms, eliminate_g=cfg.eliminate_g,
                               wall_treatment=treatment,
                               iterates=None if cfg.iterates == "auto" else cfg.iterates,
                               replace_terms=self.replace_terms)

    def solve_phase(self, problem, X, verbose, run: Run) -> Solution:
        return self.newton(problem, X, self.config, verbose, run)

    def globalized(self, problem: HeapFlowProblem, X: PETSc.Vec, verbose: bool,
                   run: Run = Run()) -> Solution:
        """Solve from X with ``config.globalization``: ``auto`` = Newton with the merit line
        search (at most ``NEWTON_PHASE_MAX_IT`` iterations, stopped early when it stalls), then
        pseudo-transient continuation from the same start, or PTC alone from the column guess
        on friction walls (``run.column_start``, :data:`COLUMN_START_PTC`); ``newton`` or
        ``ptc``: that phase.
        ``run``: the label, options prefix and merits of the stage."""
        mode = self.config.globalization
        if mode == "auto" and run.column_start and COLUMN_START_PTC and not problem.eliminate_g:
            mode = "ptc"        # see COLUMN_START_PTC
        if mode != "auto":
            return self.solve_phase(problem, X, verbose, replace(run, phase=mode))
        start = X.copy()
        first = self.newton_phase(problem, X, verbose, run)
        if first.converged:
            start.destroy()
            return first
        if verbose:
            PETSc.Sys.Print(f"  {run.label}Newton stopped ({first.reason}); pseudo-transient "
                            "continuation from the same start")
        start.copy(X)
        start.destroy()
        sol = self._ptc_phase(problem, X, verbose, run)
        sol.log.wall_time_s += first.wall_time_s
        return _absorb(sol, first)

    def newton_phase(self, problem, X, verbose, run: Run) -> Solution:
        """The merit-line-search Newton phase of ``globalized`` (at most NEWTON_PHASE_MAX_IT,
        LOCAL_NEWTON_MAX_IT for the local law, iterations); alone, the direct attempt at the
        second-order equations from an interpolated start (``solver._run_stages``), which the
        nodal route backs up."""
        cap = LOCAL_NEWTON_MAX_IT if problem.eliminate_g else NEWTON_PHASE_MAX_IT
        return self.solve_phase(problem, X, verbose,
                                replace(run, phase="newton", max_it=min(cap, self.config.max_it)))

    def _ptc_phase(self, problem, X, verbose, run: Run) -> Solution:
        """The pseudo-transient phase of ``globalized``."""
        return self.solve_phase(problem, X, verbose,
                                replace(run, phase="ptc", max_it=self.config.max_it))

    def warm_start(self, problem: HeapFlowProblem, X: PETSc.Vec, verbose: bool) -> Solution:
        """A start next to the solution (sweeps, flow-rate control): PTC from a large first
        step, ``config.warm_ptc_dtau0``. From the solution at a neighbouring angle the merit
        search takes steps of 0.01 and PTC from dtau 10 needs 95 iterations; from 1000:
        W = 142, H = 140, 1 d, 24 -> 23.5 deg, 17 iterations (6.6 s against 28.6 s cold).
        A start closer than ``WARM_REFERENCE_ERROR`` (pointwise) takes a first step longer in
        proportion: a flow-rate control's last step at 0.5 d (0.0009 deg, the start's error
        2.2e-5) crawled through 16 PTC steps from 1000 and takes 8 from 4.6e5; the whole
        W = 142, Q* = 4.4 control 166 -> 144 Newton steps (one-off); with 10 times the
        reference its 0.5 deg step took 66 instead of 34."""
        e0 = problem.pointwise_error(X)
        closer = max(1.0, WARM_REFERENCE_ERROR / e0) if 0.0 < e0 < math.inf else 1.0
        dtau0 = min(self.config.warm_ptc_dtau0 * closer, SER.max_dtau)
        return self.solve_phase(problem, X, verbose, Run(
            phase="ptc", max_it=min(WARM_MAX_IT, self.config.max_it),
            dtau0=dtau0, label="[warm start] ",
            prefix=ROLE_PREFIXES["warm"]))

    def solve_level(self, problem: HeapFlowProblem, X: PETSc.Vec, verbose: bool,
                    allow_continuation: bool, run: Run = Run()) -> Solution:
        """Solve from X; then the SNESVI fallback; on a failed cold start the
        ``GUESS_RETRIES`` guesses, then continuation in theta from a steeper angle.
        ``run``: the stage's options prefix and merits (``newton.Run``)."""
        scene = problem.scene
        t0 = time.perf_counter()
        backup = X.copy()
        vi_ok = problem.complementarity and not problem.uses_vi \
            and self.config.complementarity == "auto" \
            and not is_fieldsplit(scene.solver["preset"])
        if run.interpolated and vi_ok and self.config.globalization == "auto":
            sol = self._interpolated_start(problem, backup, X, verbose, run)
        else:
            sol = self.globalized(problem, X, verbose, run)
            if not sol.converged and vi_ok:
                sol = self.vi_fallback(problem, backup, X, sol, verbose, run)
        if not sol.converged and allow_continuation and kind_of(scene.effects.walls).stick_slip:
            sol = self._retry_guesses(problem, X, sol, verbose, run)
        if not sol.converged and allow_continuation and self.config.continuation == "auto":
            if verbose:
                PETSc.Sys.Print(f"  direct solve failed ({sol.reason}); continuation in theta")
            sol = self.continue_theta(scene, problem, verbose, first=sol)
        backup.destroy()
        sol.log.wall_time_s = time.perf_counter() - t0
        return sol

    def _interpolated_start(self, problem, backup, X, verbose, run: Run) -> Solution:
        """A stage started from an interpolated solution, friction walls: Newton; then PTC with
        the pseudo-time term on the fluidity rows alone (``SER.rows = "fluidity"``: v is
        nearly right, the free surface's g is not); then the SNESVI fallback (Newton and PTC
        with the active-set wall bounds); then PTC on every row. W = 142, H = 140, 22.94 deg,
        0.5 d from 1 d: the Newton phase stalls after 10 steps (the surface row's g rows); the
        fluidity PTC converges in 13 with the multigrid, where PTC on every row, whose shifted
        systems the V-cycle does not solve (``pseudo_transient``), sat at pointwise error 1
        for 60 iterations, and SNESVI took 10 + 10 with LU (the stage 31 s -> 11 s)."""
        first = self.newton_phase(problem, X, verbose, run)
        if first.converged:
            return first
        sol = self._ptc_from(problem, backup, X, verbose, replace(run, ptc_rows="fluidity"),
                             first, f"Newton stopped ({first.reason}); pseudo-transient "
                             "continuation of the fluidity from the same start")
        if sol.converged:
            return sol
        sol = self.vi_fallback(problem, backup, X, sol, verbose, run)
        if sol.converged:
            return sol
        return self._ptc_from(problem, backup, X, verbose, run, sol,
                              f"SNESVI failed ({sol.reason}); pseudo-transient continuation "
                              "on every row")

    def _ptc_from(self, problem, start, X, verbose, run: Run, earlier: Solution,
                  why: str) -> Solution:
        """The PTC phase of ``run`` again from ``start`` after the ``earlier`` attempt failed
        (``why``: the progress line)."""
        if verbose:
            PETSc.Sys.Print(f"  {run.label}{why}")
        start.copy(X)
        return _absorb(self._ptc_phase(problem, X, verbose, run), earlier)

    def _retry_guesses(self, problem, X, sol, verbose, run: Run) -> Solution:
        for factor in GUESS_RETRIES:
            if verbose:
                PETSc.Sys.Print(f"  solve failed ({sol.reason}); again from the column guess "
                                f"with {factor:g} of the wall drag")
            Xr = initial_guess(problem, drag_factor=factor, kind="column",
                               floor=self.config.guess_floor)
            # the default pseudo-time rule: DEEP_TAIL_RULE was measured from the centre-drag
            # column (W = 142, H = 140, 21.7 deg from the full-drag one with it: 2598 Newton
            # steps, the theta continuation; 52 without)
            retry = self.globalized(problem, Xr, verbose, replace(run, deep_tail=False))
            for phase in retry.phases:
                phase["guess_drag"] = factor
            sol = _absorb(retry, sol)
            if sol.converged:
                Xr.copy(X)
            Xr.destroy()
            sol = replace(sol, X=X)       # (the retry's own state Xr is gone)
            if sol.converged:
                break
        return sol

    def vi_fallback(self, problem: HeapFlowProblem, start: PETSc.Vec, X: PETSc.Vec,
                    failed: Solution, verbose: bool, run: Run = Run()) -> Solution:
        """The same stage again from ``start`` with SNESVI (RSLS) and the row-scaled merit
        alone. The default, semismooth wall rows with the two-merit line search, is the faster
        pair (fixed sparsity; W = 19 at 1 d in 10 Newton iterations instead of 32), but on a
        wall that sticks almost everywhere (mu_w = 1, W = 19, 0.25 d) it stalls where the
        active-set method with the scaled merit converges. Same discrete solution (tested)."""
        if verbose:
            PETSc.Sys.Print(f"  solve failed ({failed.reason}); again with SNESVI and the "
                            "row-scaled merit")
        vi = self.problem(problem.scene, problem.grid, snesvi=True)
        Xv = start.copy()
        sol = _absorb(self.globalized(vi, Xv, verbose, replace(
            run, label=run.label + "[vi] ", accept_plain=False)), failed)
        if sol.converged:
            Xv.copy(X)
        Xv.destroy()
        if sol.converged:
            return replace(sol, scene=problem.scene, X=X)
        # a failed retry reports the first attempt's state, with the iterations of both
        log = failed.log
        log.snes_its, log.ksp_its = sol.snes_its, sol.ksp_its
        log.phases, log.history = sol.phases, sol.history
        return failed

    def continue_theta(self, scene: Scene, problem: HeapFlowProblem, verbose: bool,
                       first: Solution) -> Solution:
        """Natural-parameter continuation in theta, from a steeper angle down to the target.

        Near the onset of flow the flowing solution sits close to a bifurcation and Newton's
        basin shrinks; steeper flows converge from the column guess in a few steps. Start at
        theta + ``THETA_START_OFFSET`` (capped at ``THETA_START_CAP``), warm-start every step
        from the last converged one, double the step after a success, halve it after a
        failure. Returns ``first`` (with the steps recorded) if the target is not reached."""
        target, m = scene.theta_deg, scene.material
        top = math.degrees(math.atan(m.mu_s + THETA_START_CAP * (m.mu_2 - m.mu_s)))
        start = min(target + THETA_START_OFFSET, top) if target < top else \
            max(target - THETA_START_OFFSET, 0.5 * target)
        its, kits, steps = first.snes_its, first.ksp_its, []
        phases = list(first.phases)
        theta, X, last = start, None, None
        step = target - start
        while len(steps) < THETA_MAX_STEPS:
            pb = self.problem(scene.replace(**{"control.theta_deg": theta}), problem.grid)
            Xt = X.copy() if X is not None else initial_guess(
                pb, drag_factor=self.config.guess_drag, floor=self.config.guess_floor,
                kind=self.config.initial_guess)
            sol = self.globalized(pb, Xt, verbose, Run(label=f"[theta={theta:.4g}] ",
                                                       prefix=ROLE_PREFIXES["continuation"]))
            its += sol.snes_its
            kits += sol.ksp_its
            phases += [dict(p, theta_deg=round(theta, 4)) for p in sol.phases]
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
        done = last is not None and last.scene.theta_deg == target
        sol = replace(last, problem=self.problem(scene, problem.grid), scene=scene) \
            if done else first
        sol.log.continuation, sol.log.snes_its, sol.log.ksp_its = steps, its, kits
        sol.log.phases = phases
        return sol

    def continue_local_eps(self, scene: Scene, sol: Solution, verbose: bool,
                           n_stage: int) -> tuple[Solution, list]:
        """The local law from eps = ``LOCAL_EPS_FIRST`` to the scene's eps on the scene's grid,
        each eps started from the previous solution at fixed stress
        (``HeapFlowProblem.continue_local_eps``); a failed step is retried from the last
        solution with the next, gentler ratio of ``LOCAL_EPS_RATIOS``. Returns the last
        solution (converged or not) and the stage record of every attempted eps."""
        target = float(scene.effects.local_eps)
        records, eps_done, k = [], LOCAL_EPS_FIRST, 0
        while eps_done > target * (1 + 1e-9):
            eps = max(target, round(eps_done * LOCAL_EPS_RATIOS[k], 12))
            if eps >= eps_done:     # rounding stalled (eps_done ~ 1e-12, target 0): the target
                eps = target
            sc = scene.replace(**{"effects.local_eps": eps}) if eps != target else scene
            problem = self.problem(sc, sol.grid)
            X = sol.X.copy()
            problem.continue_local_eps(X, eps_done)
            if verbose:
                PETSc.Sys.Print(f"  stage {n_stage + len(records) + 1}: local_eps = {eps:.4g} "
                                f"(ratio {eps / eps_done:.2f})")
            role = "scene" if eps == target else "continuation"
            trial = self.solve_phase(problem, X, verbose, Run(
                max_it=LOCAL_NEWTON_MAX_IT, prefix=ROLE_PREFIXES[role]))
            records.append(stage_record(trial, sc.geometry.H, [sc.geometry.dx, sc.geometry.dz],
                                        local_eps=eps))
            if trial.converged:
                sol, eps_done = trial, eps
                continue
            if k + 1 == len(LOCAL_EPS_RATIOS):
                return replace(trial, reason=trial.reason + " (local_eps continuation stopped "
                               f"at {eps_done:.3g})"), records
            X.destroy()
            k += 1
            if verbose:
                PETSc.Sys.Print(f"  local_eps = {eps:.4g} failed ({trial.reason}); again with "
                                f"the ratio {LOCAL_EPS_RATIOS[k]:.2f}")
        return sol, records
