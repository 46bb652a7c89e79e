"""The dynamic form of the non-local fluidity law, integrated in time with PETSc TS.

Equations (dimensionless; t_0 is the scene's ``effects.t0``)::

    t_0 dg/dt = A^2 lap g - k(mu) g - b mu g^2 / sqrt(P),     k(mu) = dmu (mu_s - mu)/(mu_2 - mu)
    0         = div((P/g) grad v) + phi sin(theta)             (quasi-static velocity)

with the same boundary conditions as the steady form (friction walls through the semismooth
rows ``min(c ell, R)``, since TS's implicit steps run plain ``newtonls``). The system is an
index-1 DAE in the unknowns (ell, ln g): ``F(t, U, U') = 0`` with U' entering only the g rows
(``fluidity.fluidity_rate``). It is integrated by TSBDF with adaptive steps from the steady-form
solution to ``t_end t_0`` (default 1000 t_0, as in the paper).

The steady states of the dynamic form satisfy the dynamic form's right-hand side = 0, which is
*not* the steady form's equation: for mu > mu_s its homogeneous solution is g_loc as in the
steady form, but the linear rate k(mu) differs from c(mu) = |k(mu)| in the creeping region and
the nonlinear term b mu g^2 / sqrt(P) replaces c g_loc. The difference between the two forms is
what the paper's Fig. 2 shows; :func:`relax` reports it.

Time only enters through t / t_0 (the right-hand side does not contain t_0), so the state at
t_end t_0 does not depend on t_0; the tests check it.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
from petsc4py import PETSc

from . import interrupt, parallel
from .multigrid import GalerkinMG, factorise_instead
from .options import OptionsScope
from .presets import PRESETS
from .problem import HeapFlowProblem
from .solution import Solution, ts_reason_name


KSP_RTOL = 1e-10
"""GMRES tolerance of the implicit steps with the multigrid: the steps' Newton iterations stop
on the unscaled residual (rtol 1e-10, atol 1e-12), which the row-scaled GMRES residual bounds
only loosely. To 1e-4 (the steady form's inexact Newton), the W = 19, 26.1 deg run stalled at
|F| = 1.1e-7 in its step at t = 179 t_0 (DIVERGED_LINE_SEARCH); to 1e-8 and 1e-10 it ran, at
about the same cost (2 to 3 GMRES iterations per Newton step at 1e-4)."""


STEADY_RATE = 1e-6
"""The dynamic form counts as converged when its end state's max |t_0 d ln g/dt| is at most
this: the slowest relaxation rate of the linearised dynamic form is O(0.01) per t_0 on the
paper's scenes, so 1000 t_0 leave any transient far below it, and BDF's error control (1e-4)
lets through less. ``effects.t_end = 2`` ends far above it (tests/test_dynamic.py)."""


def relax(problem: HeapFlowProblem, X: PETSc.Vec, verbose: bool = True,
          rtol: float = 1e-4, atol: float = 1e-4) -> dict:
    """Integrate the dynamic form from X (updated in place) to ``t_end t_0``.

    ``problem`` must be built for ``effects.form = "dynamic"``. Adaptive TSBDF steps with
    error tolerances ``rtol`` and ``atol`` on (ell, ln g) (ln g: an absolute 1e-4 is a relative
    1e-4 on g). Every PETSc TS option works under the prefix ``-ts_`` (``-ts_monitor``,
    ``-ts_type``, ``-ts_adapt_*``), and so do the scene's ``solver.options``. Returns {steps,
    rejected, t_end, wall_time_s, rate_max}: rate_max = max |t_0 d ln g/dt| at the end, the
    distance from a steady state.
    """
    if not problem.dynamic:
        raise ValueError("relax needs a problem built for effects.form = 'dynamic'")
    sc, gr = problem.scene, problem.grid
    t0 = float(sc.effects.t0)
    t_end = float(sc.effects.t_end) * t0
    ts, F, J = _make_ts(problem, t0, t_end, rtol, atol)
    report = {"last": time.perf_counter()}

    def monitor(ts, step, t, U):
        if interrupt.requested(ts.getComm()):
            ts.setConvergedReason(PETSc.TS.ConvergedReason.DIVERGED_STEP_REJECTED)
            return
        now = time.perf_counter()
        if verbose and (now - report["last"] > 2.0 or t >= t_end):
            report["last"] = now
            PETSc.Sys.Print(f"  dynamic form: step {step}, t = {t / t0:.4g} t_0 of "
                            f"{t_end / t0:.4g} t_0")

    ts.setMonitor(monitor)
    start = time.perf_counter()
    with OptionsScope(sc.solver["options"]):    # the scene's solver options apply here too
        ts.setFromOptions()
        ts.solve(X)
    interrupt.check(ts.getComm())
    wall = time.perf_counter() - start
    if problem.complementarity:
        # a sticking wall node ends at v = +-(the linear solver's error) (GMRES: 1e-20), which
        # the stick/slip split would count as slip: put it on the bound, as a steady solve does
        problem.snap_to_bound(X)
    # distance from a steady state: the g rows' rate at the end (the steady rows, no U')
    p, _ = problem.evaluate(X)
    R = p.owned_rows(p.R)[..., 1]
    w = (problem.material.mu_2 - p.mu.reshape(R.shape)) ** 2
    area = p.area(p.own).reshape(R.shape)
    g = p.g[p.own].reshape(R.shape)
    local = float(np.max(np.abs(R) / (w * area * g), initial=0.0))    # |t_0 d ln g / dt|
    rate_max = parallel.largest(gr.da.getComm(), local)
    out = {"steps": ts.getStepNumber(), "rejected": ts.getStepRejections(),
           "t_end_over_t0": ts.getTime() / t0, "wall_time_s": wall,
           "rate_max": rate_max, "converged_reason": ts_reason_name(ts.getConvergedReason())}
    for obj in (ts, F, J):
        obj.destroy()
    if not math.isfinite(rate_max):
        raise FloatingPointError("dynamic form: the integration produced a non-finite state")
    return out


def _make_ts(problem: HeapFlowProblem, t0: float, t_end: float, rtol: float, atol: float):
    """TSBDF on the problem's implicit function F(t, U, U') = 0 (``HeapFlowProblem.ifunction``,
    ``ijacobian``), first step 1e-3 t_0, to t_end; Newton inside each step, its linear solver
    from :func:`_linear_solver`."""
    gr = problem.grid
    ts = PETSc.TS().create(comm=gr.da.getComm())
    ts.setProblemType(PETSc.TS.ProblemType.NONLINEAR)
    ts.setType(PETSc.TS.Type.BDF)
    F = gr.da.createGlobalVec()
    J = gr.da.createMatrix()
    ts.setIFunction(problem.ifunction, F)
    ts.setIJacobian(problem.ijacobian, J)
    ts.setTime(0.0)
    ts.setTimeStep(1e-3 * t0)
    ts.setMaxTime(t_end)
    ts.setMaxSteps(100000)
    ts.setExactFinalTime(PETSc.TS.ExactFinalTime.MATCHSTEP)
    ts.setTolerances(rtol=rtol, atol=atol)
    snes = ts.getSNES()
    snes.setType("newtonls")
    _linear_solver(snes.getKSP(), problem)
    snes.setTolerances(rtol=1e-10, atol=1e-12, max_it=30)
    return ts, F, J


def solve_dynamic(scene, solve_steady, verbose: bool = True, comm=None, start=None,
                  continues=None):
    """The dynamic form's state at t_end t_0, started from the steady-form solution.

    ``solve_steady(scene, verbose=, comm=)`` solves the steady form first (``solver.solve``
    passes itself, with every robustness measure). Returns the Solution of the dynamic problem
    (``X`` the end state) with ``dynamic = {the relax report, steady_form: {Q_star, ...}}``.
    ``start`` = (grid, X): integrate from X instead (``--initial``: ``continues`` is the
    saved run, ``ngfpetsc.restart.SavedRun``, whose time and steady-form Q* the record
    carries on: ``t_total_over_t0`` = its time + t_end).
    """
    if start is None:
        steady_scene = scene.replace(**{"effects.form": "steady"})
        steady = solve_steady(steady_scene, verbose=verbose, comm=comm)
        if not steady.converged or steady.static:
            return steady
        q_steady, t_before = steady.flow_rate(), 0.0
        grid, X = steady.grid, steady.X.copy()
        what = "the steady-form solution"
    else:
        grid, X = start
        steady = Solution(scene=scene, grid=grid, X=X, problem=None, converged=False,
                          reason="")
        before = (continues.summary.get("dynamic_form") or {}).get("steady_form") or {}
        q_steady, t_before = before.get("Q_star"), continues.dynamic_time
        what = f"the state saved in {continues.path} (t = {t_before:g} t_0)"
    problem = HeapFlowProblem(scene, grid)
    if verbose:
        PETSc.Sys.Print(f"  dynamic form: TSBDF from {what} for {scene.effects.t_end:g} t_0")
    report = relax(problem, X, verbose=verbose)
    if start is not None:
        steady.log.wall_time_s = report["wall_time_s"]
    q_dyn = replace(steady, X=X, grid=grid).flow_rate()
    report["t_total_over_t0"] = t_before + report["t_end_over_t0"]
    report["steady_form"] = {"Q_star": q_steady, "Q_star_relative_difference":
                             None if q_steady is None else q_dyn / q_steady - 1.0}
    reached = math.isfinite(report["rate_max"]) and report["t_end_over_t0"] >= \
        scene.effects.t_end * (1 - 1e-9)
    report["reached_t_end"] = bool(reached)
    converged = reached and report["rate_max"] <= STEADY_RATE
    if not reached:
        reason = f"TS stopped at t = {report['t_end_over_t0']:.4g} t_0"
    elif not converged:
        reason = (f"not steady at t_end = {scene.effects.t_end:g} t_0: max |t_0 d ln g/dt| "
                  f"= {report['rate_max']:.2g} > {STEADY_RATE:g} (a longer "
                  "effects.t_end, or --initial on this run's output, relaxes further)")
    else:
        reason = "steady: max |t_0 d ln g/dt| <= " + f"{STEADY_RATE:g}"
    # the time integration's record: the steady form's log (its stages), the TS's state
    return replace(steady, problem=problem, X=X, scene=scene,
                   pointwise_error=problem.pointwise_error(X), dynamic=report,
                   converged=converged, reason=reason)


def _linear_solver(ksp: PETSc.KSP, problem: HeapFlowProblem):
    """The linear solver of the implicit steps: with the ``mg`` preset (the default) on a grid
    above ``-pc_gmg_direct_points``, GMRES to ``KSP_RTOL`` preconditioned by one V-cycle of
    ``multigrid.GalerkinMG`` (the steady form's preconditioner; the time derivative only adds
    shift / |CV| to the diagonal of the g rows); otherwise MUMPS LU. ``-ksp_*`` / ``-pc_*``
    on the command line override either (TS reads the options database after this).

    W = 19, H = 20, 0.125 d, 26.1 deg, 1000 t_0 (one-off, ``-log_view``): the same 48 steps and
    133 Newton iterations with either, the end state equal to 1.6e-15 relative, 8.6 to 9.4 s of
    TSStep instead of 24.5 s with MUMPS.
    """
    sc, da = problem.scene, problem.grid.da
    if sc.solver["preset"] == "mg" and not factorise_instead(da, sc.solver["options"]):
        mg = PRESETS["mg"]
        ksp.setType(mg["ksp_type"])
        ksp.setGMRESRestart(mg["ksp_gmres_restart"])
        ksp.setTolerances(rtol=KSP_RTOL, atol=mg["ksp_atol"], max_it=mg["ksp_max_it"])
        pc = ksp.getPC()
        pc.setType("python")
        context = GalerkinMG()
        context.da = da         # not through TS.setDM: the DMDA carries the steady SNES's callbacks
        pc.setPythonContext(context)
    else:
        ksp.setType("preonly")
        ksp.getPC().setType("lu")
        ksp.getPC().setFactorSolverType("mumps")
