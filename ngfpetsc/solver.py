"""Solve a scene: the plan of stages (grid levels, depths, eps), each stage started from the last.

``solve(scene)`` is the one entry point (the command line, sweeps, flow-rate control and the
studies call it). It reads the solver configuration once (``ngfpetsc.config.read``: code
defaults < scene ``solver.*`` < ``-ngf_*`` options) and builds the plan:

* grid levels: coarser grids first (``ngfpetsc.sequencing.levels``, down to 1 d), each finer
  grid started from the interpolated coarser solution (``solver.grid_sequence``);
* depths: narrow deep channels are solved shallower first (:func:`depth_plan`), and a deep
  layer whose direct solve fails is retried that way;
* the local rheology: its grid levels at eps = ``strategy.LOCAL_EPS_FIRST``, then the
  continuation in eps on the scene's grid;
* a warm start (``X0``: sweeps, flow-rate control): pseudo-transient continuation on the
  scene's grid, a cold solve if it fails;
* the non-local law: every stage above with the nodal scheme (sqrt(P) of the source at the
  node, mu = |grad v| / g), but the scene's grid with the second-order one (the cell-mean
  sqrt(P) and the face stress ratio, ``problem.stepping_stone_changes``): straight from the
  interpolated coarser solution where there is one (``solver.second_order_start``), else (a
  cold start on the scene's grid, a warm start, a solve whose nodal state will start others:
  ``starts_others``, or when the direct attempt fails) in a last stage started from the
  nodal solution on the scene's grid (:func:`_finish_second_order`).

Every stage but the last (but not a warm start's nodal stage, :func:`_warm_start`, nor the
nodal stage of a solve that starts others) is solved to ``-ngf_intermediate_rtol``
(:func:`intermediate_rtol`), the last to the scene's ``pointwise_rtol``. The first stage starts
from the column guess (``ngfpetsc.guess``). How one stage is solved (Newton, PTC, SNESVI
fallback, retries, theta continuation) is ``ngfpetsc.strategy``; one SNES run is
``ngfpetsc.newton``.
"""
from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
from petsc4py import PETSc

from . import config, interrupt, parallel, restart
from .column import column_profile, flowing_depth, require_steady_flow
from .config import OptionError  # noqa: F401  (re-exported: raised by a refused -snes_type)
from .grid import Grid, create_grid, half_width
from .guess import initial_guess, make_feasible, perturb, tail_reaches_floor
from .multigrid import COARSE_FACTOR_PREFIX
from .newton import MUMPS_WORKSPACE_RETRIES, Run
from .options import ROLE_PREFIXES
from .problem import HeapFlowProblem, stepping_stone_changes
from .pseudo_transient import DEEP_TAIL_RULE
from .restart import SavedRun
from .scene import Scene, SceneError
from .sequencing import FIRST_DEPTH, depth_steps, extend_depth, levels, prolong
from .solution import Solution, second_order, stage_record, stages_done
from .strategy import LOCAL_EPS_FIRST, Strategy
from .wall_laws import DEPTH_PLAN_DRAG, kind_of

__all__ = ["solve", "Solution", "OptionError", "depth_plan", "failure_message", "scene_grid"]


def solve(scene: Scene, X0: PETSc.Vec | None = None, mms=None, verbose: bool = True,
          comm=None, coarse: Solution | None = None,
          strategy: Strategy | None = None, initial: SavedRun | None = None,
          starts_others: bool = False) -> Solution:
    """Solve the steady problem of ``scene``; raises :class:`NoFlowError` where none exists.

    Without ``X0`` (and ``solver.grid_sequence = "auto"``) the solve runs on the grid sequence of
    ``ngfpetsc.sequencing.levels``, each level started from the previous one; ``coarse``, a
    converged solution of the same scene on a coarser grid, stands for those levels (the
    scene's grid then starts from it interpolated, as the last level of a sequence would:
    W = 142, H = 140, 0.5 d from 1 d: 11 Newton iterations, against 25 for the same start
    taken as a warm start ``X0``, when measured with the nodal route). ``strategy``: how
    each stage is solved (default ``Strategy(config.read(scene.solver))``). Returns the
    :class:`Solution` on the scene's grid, or, when a stage fails, that stage's unconverged
    solution (``converged`` False; the caller decides whether that is an error). ``levels``
    records every stage.
    ``initial``: an earlier run's results (``ngfpetsc.restart``) as the start: on the same
    nodes a warm start ``X0``, on another spacing a ``coarse`` level; the dynamic form
    continues its time integration from them.
    ``starts_others``: the solution will be the warm start of solves at nearby parameters
    (sweeps, flow-rate control, fits). The scene's grid then takes its nodal stage before the
    second-order one even where an interpolated start could go straight to the second-order
    equations (``solver.second_order_start``), because a warm start continues from the nodal
    state (``Solution.start_state``): from the second-order state, W = 142, H = 140, 0.5 d,
    30 -> 29.5 deg, the warm start's PTC stalled with either scheme and the solve fell back to
    a cold start (171 Newton steps against 39 from the nodal state; one-off).
    """
    g = scene.geometry
    if initial is not None:
        restart.check(initial, scene)
        grid, X0, coarse = _saved_start(scene, initial, comm)
    if scene.effects.form == "dynamic" and mms is None:
        from .dynamic import solve_dynamic     # (dynamic does not import this module)
        if initial is not None:
            if X0 is None:
                X0 = make_feasible(HeapFlowProblem(scene, grid),
                                   prolong(coarse.grid, coarse.X, grid))
            return solve_dynamic(scene, solve, verbose=verbose, comm=comm,
                                 start=(grid, X0), continues=initial)
        return solve_dynamic(scene, solve, verbose=verbose, comm=comm)
    if mms is None and math.tan(scene.theta) <= scene.material.mu_s:
        return Solution(scene=scene, grid=scene_grid(scene, g.H, g.dx, g.dz, comm), X=None,
                        problem=None, converged=True, static=True,
                        reason="STATIC: tan(theta) <= mu_s, no part of the layer yields")
    if mms is None:
        require_steady_flow(scene.theta, scene.material)
    strategy = strategy or Strategy(config.read(scene.solver))
    cfg = strategy.config
    verbose = verbose and not cfg.quiet
    warm = None              # a failed warm start (its stages' records and time)
    if initial is None:      # (a saved start has built the scene's grid already)
        grid = scene_grid(scene, g.H, g.dx, g.dz, comm, mms) if X0 is not None else None
    if X0 is not None and X0.getSize() != grid.dofs:
        X0 = None        # a start from another grid layout: solve cold
    if X0 is not None and mms is None and cfg.grid_sequence == "auto":
        sol = _warm_start(scene, grid, X0, strategy, verbose, saved=initial is not None)
        if sol.converged:
            return sol
        warm = sol
        X0 = None
    sol = _run_plan(scene, X0, mms, comm, coarse, strategy, verbose, starts_others)
    if warm is not None:     # the record names the failed warm start first, its steps and time
        log = sol.log        # in the totals
        log.levels[:0] = [dict(r, abandoned=True) for r in warm.levels]
        log.snes_its_total += warm.snes_its_total
        log.ksp_its_total += warm.ksp_its_total
        log.wall_time_s += warm.wall_time_s
    return sol


def _saved_start(scene: Scene, saved: SavedRun, comm):
    """(grid, X0, coarse) of a solve started from an earlier run: the scene's grid, and the
    saved state on it when it has the same nodes, else (X0 None) a converged level on the
    saved spacing that the scene's grid is interpolated from (``sequencing.prolong``)."""
    g = scene.geometry
    grid = scene_grid(scene, g.H, g.dx, g.dz, comm)
    if restart.same_nodes(saved, grid):
        return grid, restart.state_on(saved, grid), None
    level = scene_grid(scene, saved.H, saved.dx, saved.dz, comm)
    if not restart.same_nodes(saved, level):
        raise SceneError(f"{restart.KEY}: the fields in {saved.path} are not on a grid of "
                         f"spacing {saved.dx:g} x {saved.dz:g} over W = {g.W:g}, H = {g.H:g}")
    return grid, None, Solution(scene=scene, grid=level, X=restart.state_on(saved, level),
                                problem=None, converged=True, reason=f"saved in {saved.path}")


def _warm_start(scene: Scene, grid: Grid, X0: PETSc.Vec, strategy: Strategy,
                verbose: bool, saved: bool = False) -> Solution:
    """PTC from ``X0`` on the scene's grid (``Strategy.warm_start``), then the second-order stage
    where the scene has one; X0 is not changed. ``saved``: X0 is an earlier run's result
    (``initial``), solved directly with the scene's own equations when it nearly solves them.
    The result's ``levels`` record every stage it ran, also when it failed (then :func:`solve`
    keeps them, marked given up, before the cold solve's)."""
    g = scene.geometry
    t_warm = time.perf_counter()
    X = X0.copy()
    second_order_next = bool(stepping_stone_changes(scene))
    # The nodal solve converges to the scene's pointwise_rtol even where the second-order stage
    # follows: two PTC steps from dtau 1000 reach 3e-3 pointwise with |F| still 0.35 (W = 142,
    # H = 140, 1 d, 23.5 -> 23 deg), and the cell-mean stage's Newton steps from there were cut
    # to 0.005; its fallbacks ended in a cold start (197 Newton iterations, 31 s instead of 5).
    own = strategy.problem(scene, grid) if saved else None
    records = []
    if saved and second_order_next and own.pointwise_error(X) <= intermediate_rtol(strategy.config):
        # a saved result that already solves the scene's own equations to the stepping
        # stones' accuracy: no nodal stage, which would move it by the nodal scheme's
        # O(h^1.5) and back. (Not for the warm starts of sweeps and flow-rate control: their
        # solutions keep the nodal state, the start of a finer grid, Solution.nodal_X.)
        sol = strategy.warm_start(own, X, verbose)
        record = stage_record(sol, g.H, [g.dx, g.dz], warm_start=True, **own_scheme(scene))
        if sol.converged:
            return _with_stages(sol, [record], t_warm)
        records.append(dict(record, abandoned=True))
        X0.copy(X)
    sol = strategy.warm_start(strategy.problem(start_scene(scene), grid), X, verbose)
    if sol.converged:
        records.append(stage_record(sol, g.H, [g.dx, g.dz], warm_start=True))
        if second_order_next:
            sol, record = _finish_second_order(scene, sol, strategy, verbose)
            records.append(record)
        if sol.converged or not second_order_next:
            return _with_stages(sol, records, t_warm)
        # the second-order stage failed: the attempt is abandoned, its states with it
        sol.X.destroy()
        sol.nodal_X.destroy()
        return replace(_with_stages(sol, records, t_warm), X=None, nodal_X=None)
    if verbose:
        PETSc.Sys.Print(f"  warm start failed ({sol.reason}); cold solve with grid sequencing")
    X.destroy()
    records.append(stage_record(sol, g.H, [g.dx, g.dz], warm_start=True))
    # (the record of a discarded attempt keeps no state)
    return _with_stages(replace(sol, X=None), records, t_warm)


def _run_plan(scene: Scene, X0, mms, comm, coarse, strategy: Strategy, verbose: bool,
              starts_others: bool = False) -> Solution:
    """The stages of a cold (or ``X0``-started) solve, and the local law's eps continuation."""
    g, cfg = scene.geometry, strategy.config
    cold = X0 is None and mms is None and coarse is None
    plan = levels(g.W, g.H, g.dx, g.dz, coarsest=1.0) \
        if cfg.grid_sequence == "auto" and cold else [(g.dx, g.dz)]
    depths = depth_plan(scene, plan[0][1], cfg.depth_continuation) if cold else [g.H]
    eps_steps = X0 is None and mms is None and scene.effects.rheology == "local" \
        and float(scene.effects.local_eps) < LOCAL_EPS_FIRST
    t0 = time.perf_counter()
    records, continued, prev = [], [], coarse
    while True:
        stages = [(plan[0], H, None) for H in depths[:-1]] + [(lv, g.H, None) for lv in plan]
        if eps_steps:     # grid levels at the first eps, then (below) the eps continuation
            stages = [(lv, g.H, LOCAL_EPS_FIRST) for lv in plan]
        n_before = len(records)
        sol = _run_stages(scene, stages, prev, X0, mms, comm, strategy, verbose, records,
                          continued, nodal_route=starts_others)
        prev = None       # a given coarse solution serves the first pass only
        failed_first = not sol.converged and len(stages_done(records[n_before:])) == 1
        if not (failed_first and depths == [g.H] and cfg.depth_continuation == "auto"
                and g.H > FIRST_DEPTH and X0 is None and mms is None and not eps_steps):
            break
        # The direct solve of a deep layer failed: continuation in depth from FIRST_DEPTH instead
        # (W = 19, H = 60 at 24 deg: the direct solve stalls, 20 -> 40 -> 60 d converges).
        if verbose:
            PETSc.Sys.Print(f"  direct solve failed ({sol.reason}); continuation in depth")
        records[-1]["abandoned"] = True
        depths = depth_steps(g.H, plan[0][1])
    if eps_steps and sol.converged:
        sol, eps_records = strategy.continue_local_eps(scene, sol, verbose, n_stage=len(records))
        records += eps_records
    if sol.converged and stepping_stone_changes(scene) and not second_order(records[-1]):
        # the scene's own equations last, from the nodal solution on its grid
        sol, record = _finish_second_order(scene, sol, strategy, verbose, mms)
        records.append(record)
    sol = _with_stages(sol, records, t0)
    sol.log.continuation = continued
    if not sol.converged and len(stages) > 1:
        # (the stages' records, not attempts given up; a failed second-order stage after the
        # nodal one on the scene's grid is the plan's last stage, its reason says so)
        done = min(len(stages_done(records[n_before:])), len(stages))
        sol = replace(sol, reason=sol.reason + f" (at stage {done} of {len(stages)})")
    return sol


def _with_stages(sol: Solution, records: list, t0: float) -> Solution:
    """``sol`` as the result of a whole solve: its stages' records, their summed iteration
    counts, and the wall time since ``t0``."""
    log = sol.log
    log.levels = records
    log.snes_its_total = sum(r["snes_its"] for r in records)
    log.ksp_its_total = sum(r["ksp_its"] for r in records)
    log.wall_time_s = time.perf_counter() - t0
    return sol


REPLICATED_POINTS = 50_000
"""With ``-ngf_replicated_start``, a cold first stage on at most this many points, followed
by others, is solved whole on every rank (:func:`_replicated_stage`; its record says
``whole_on_every_rank``): W = 142, H = 140 at 1 d has 10080 on the half width."""


def _replicated_stage(comm, grid_points: int, cold: bool, last: bool, cfg) -> bool:
    """Whether a stage runs whole on every rank (its own copy on ``PETSc.COMM_SELF``) instead
    of on the ranks of ``comm`` together: a cold first stage that only starts later ones, of
    at most ``REPLICATED_POINTS`` points, on more than one rank. Its Newton path is then the
    one-rank path on any rank count: on the ranks together the cold 1 d level of W = 142,
    H = 140 took 28 / 28 / 29 / 34 PTC steps on 1 / 2 / 3 / 4 ranks at 24 deg, the
    multigrid's inexact steps differing with the partition (docs/numerics.md, "Where the
    4-rank scatter was", "Where the rank dependence is"), and with it 28 on every rank
    count. Off by default: on this 2-core
    machine two copies of the stage took 2.47 to 2.63 s where the two ranks together took
    1.13 to 1.95 s and one rank 1.74 to 2.61 s (W = 142, H = 140, 0.5 d, three alternating
    runs, one-off): the copies compete for the cores."""
    size = (comm or PETSc.COMM_WORLD).getSize()
    opts = PETSc.Options()
    layout = opts.hasName("da_processors_x") or opts.hasName("da_processors_y")
    return cfg.replicated_start and cold and not last and size > 1 and not layout \
        and grid_points <= REPLICATED_POINTS


def _replicated_solve(solve_stage, comm):
    """Run ``solve_stage()`` (a stage on every rank's own copy) and stop every rank if it
    stopped on any: a Ctrl-C or an error seen on one copy only would otherwise leave the
    others waiting for it in the next collective call."""
    stopped = None
    try:
        sol = solve_stage()
    except BaseException as exc:           # (KeyboardInterrupt too)
        stopped = exc
    if parallel.on_any(comm or PETSc.COMM_WORLD, stopped is not None):
        if stopped is not None:
            raise stopped
        raise KeyboardInterrupt if interrupt.requested() else RuntimeError(
            "the replicated first stage stopped on another rank (-ngf_replicated_start)")
    return sol


def _on_comm(sol: Solution, target: Grid, strategy: Strategy, mms) -> Solution:
    """A replicated stage's solution (on ``COMM_SELF``, the same on every rank) as a solution
    on ``target``, the stage's grid on the solve's ranks: rank 0's state, verdict and record,
    so that every rank continues alike even if the copies differed."""
    g = sol.grid
    assert (g.nz, g.ncols) == (target.nz, target.ncols), "the same nodes on both grids"
    mpi = target.da.getComm().tompi4py()
    full = sol.X.getArray(readonly=True).reshape(g.nz, g.ncols, 2)   # one process: natural
    mine = (full, sol.converged, sol.reason, sol.pointwise_error, sol.factor_code, sol.log)
    full, converged, reason, error, code, log = mpi.bcast(mine if mpi.rank == 0 else None,
                                                          root=0)
    (xs, ys), (xm, ym) = target.da.getCorners()
    X = target.da.createGlobalVec()
    X.getArray().reshape(ym, xm, 2)[...] = full[ys:ys + ym, xs:xs + xm]
    vi = sol.problem is not None and sol.problem.uses_vi
    if sol.problem is not None:
        sol.problem.release_assembly()
    for vec in (sol.X, sol.nodal_X):
        if vec is not None:
            vec.destroy()
    g.da.destroy()
    return replace(sol, grid=target, X=X, nodal_X=None, converged=converged, reason=reason,
                   pointwise_error=error, factor_code=code, log=log,
                   problem=strategy.problem(sol.scene, target, mms=mms, snesvi=vi))


def _run_stages(scene: Scene, stages: list, prev: Solution | None, X0, mms, comm,
                strategy: Strategy, verbose: bool, records: list, continued: list,
                nodal_route: bool = False) -> Solution:
    """Solve ``stages`` ((dx, dz), H, eps) in turn, each from the last (or from ``prev``,
    ``X0``, the column guess); appends to ``records`` a record per stage and to ``continued``
    the theta-continuation steps; stops at the first failure.

    Every stage solves the nodal scheme, but the scene's grid started from an interpolated
    coarser solution, which solves the scene's own equations straight away (with
    ``solver.second_order_start = "interpolated"``, the default, and not ``nodal_route``);
    should that fail, the nodal stage from the same start (:func:`_direct_second_order`), and
    ``_finish_second_order``. W = 142, H = 140, 0.5 d: 8 Newton steps there instead of 5 + 5
    (runs/bench/results; 6 since the linear fluidity step, ``grid.fluidity_falls_linearly``)."""
    g = scene.geometry
    for k, ((dx, dz), H, eps) in enumerate(stages):
        changes = {}
        if (dx, dz) != (g.dx, g.dz):
            changes["geometry.spacing"] = [dx, dz]
        if H != g.H:
            changes["geometry.H"] = H
        if eps is not None:
            changes["effects.local_eps"] = eps
        on_scene_grid = (dx, dz) == (g.dx, g.dz) and H == g.H
        interpolated = prev is not None and prev.grid.H == H
        # the scene's own (second-order) equations straight from the interpolated coarser
        # solution, without a nodal stage on the scene's grid (second_order_start)
        own = on_scene_grid and interpolated and eps is None and mms is None \
            and strategy.config.second_order_start == "interpolated" and not nodal_route \
            and bool(stepping_stone_changes(scene))
        sc = scene.replace(**changes) if changes else scene
        if not own:
            sc = start_scene(sc)
        # a stage that only starts another (a coarser grid, a shallower layer, the nodal
        # equations before the second-order stage) is solved to intermediate_rtol; the nodal
        # stage of a solve that starts others is handed on, so it is converged like the last
        last = on_scene_grid and (own or nodal_route or not stepping_stone_changes(scene))
        grid = scene_grid(scene, H, dx, dz, comm, mms=mms)
        replicated = _replicated_stage(comm, int(np.prod(grid.da.getSizes())),
                                       k == 0 and prev is None and X0 is None and mms is None,
                                       last, strategy.config)
        if replicated:      # the stage on every rank's own copy; ``target`` takes its result
            target, grid = grid, scene_grid(scene, H, dx, dz, PETSc.COMM_SELF, mms=mms)
        problem = strategy.problem(sc, grid, mms=mms)
        cfg = strategy.config
        column_start = prev is None and X0 is None and mms is None \
            and kind_of(sc.effects.walls).stick_slip
        deep_tail = column_start and _deep_tail(problem, cfg)
        X = _stage_start(problem, prev, X0, mms, cfg,
                         floor=DEEP_TAIL_RULE["guess_floor"] if deep_tail else cfg.guess_floor)
        if prev is not None and prev.problem is not None:
            prev.problem.release_assembly()     # the coarser stage is done with assembling
        if verbose and len(stages) > 1:
            PETSc.Sys.Print(f"  stage {k + 1}/{len(stages)}: H = {H:g}, spacing {dx:g} x {dz:g}, "
                            f"{grid.dofs} unknowns"
                            + (", the second-order scheme" if own else "")
                            + (", whole on every rank" if replicated else ""))
        run = Run(prefix=ROLE_PREFIXES["scene" if on_scene_grid else "coarse"],
                  accept_plain=prev is None or LINESEARCH_PLAIN_ON_REFINED,
                  pointwise_rtol=None if last else intermediate_rtol(strategy.config),
                  interpolated=interpolated, column_start=column_start, deep_tail=deep_tail)
        allow = k == 0 and mms is None
        if own:
            sol, own = _direct_second_order(scene, sc, problem, X, run, strategy, verbose,
                                            allow, records, H, [dx, dz])
        elif replicated:
            sol = _replicated_solve(lambda: strategy.solve_level(
                problem, X, verbose, allow_continuation=allow, run=run), comm)
            sol = _on_comm(sol, target, strategy, mms)
        else:
            sol = strategy.solve_level(problem, X, verbose, allow_continuation=allow, run=run)
        continued += [dict(c, stage=k + 1) for c in sol.continuation]
        records.append(stage_record(sol, H, [dx, dz], **(own_scheme(scene) if own else {}),
                                    **({"whole_on_every_rank": True} if replicated else {})))
        if not sol.converged:
            break
        prev = sol
    return sol


def _direct_second_order(scene: Scene, sc: Scene, problem, X, run: Run, strategy: Strategy,
                         verbose: bool, allow_continuation: bool, records: list, H: float,
                         spacing: list):
    """The scene's own (second-order) equations on its grid straight from the interpolated
    start X: their Newton phase alone. Where it fails the attempt is recorded as given up
    (``abandoned``) and the nodal stage is solved from the same start instead, to
    intermediate_rtol (``_finish_second_order`` follows): mu_w = 1 (W = 19, 0.25 d): the direct
    attempt with the whole fallback chain converged in its last PTC after 155 Newton steps
    (186 in all, against 70 by the nodal route); no-slip walls on W = 6, H = 8, 0.25 d: it
    ended in DIVERGED_FNORM_NAN. Returns (the stage's solution, whether it solved the
    second-order equations)."""
    start = X.copy()
    sol = strategy.newton_phase(problem, X, verbose, run)
    if sol.converged:
        start.destroy()
        return sol, True
    records.append(stage_record(sol, H, spacing, abandoned=True, **own_scheme(scene)))
    if verbose:
        PETSc.Sys.Print(f"  the second-order equations failed ({sol.reason}); the nodal "
                        "equations first, from the same start")
    problem.release_assembly()
    nodal = strategy.problem(start_scene(sc), problem.grid)
    start.copy(X)
    start.destroy()
    sol = strategy.solve_level(nodal, X, verbose, allow_continuation=allow_continuation,
                               run=replace(run, pointwise_rtol=intermediate_rtol(strategy.config)))
    return sol, False


def start_scene(scene: Scene) -> Scene:
    """The scene with the nodal scheme where its own equations are the second-order one
    (``problem.stepping_stone_changes``): the coarser stages solve these, and the scene's grid
    too where it does not go straight to the second-order equations (:func:`_run_stages`).
    From the column guess on 1 d the cell-mean equations took 148 Newton iterations
    (runs/accuracy/results/cell_mean_sqrtP_w142.md); from an interpolated start, with the
    free-surface extension as it was, 96 on W = 142, H = 140, 0.5 d, from the nodal solution
    on the same grid 3 (cell_mean_stage_w142.md)."""
    changes = stepping_stone_changes(scene)
    return scene.replace(**changes) if changes else scene


def own_scheme(scene: Scene) -> dict:
    """What the last stage's record says of its equations: the scene's own choices where the
    stepping stones' differ (``source_sqrt_P = "cell_mean"``, ``stress_ratio = "face"``)."""
    names = (key.split(".")[1] for key in stepping_stone_changes(scene))
    return {name: scene.solver[name] for name in names}


def _finish_second_order(scene: Scene, prev: Solution, strategy: Strategy, verbose: bool,
                      mms=None) -> tuple[Solution, dict]:
    """The last stage: the scene's own equations (the cell-mean sqrt(P), the face stress
    ratio) on its grid, from the nodal solution ``prev`` on the same grid. Returns the stage's
    solution and its record."""
    g = scene.geometry
    if verbose:
        PETSc.Sys.Print("  last stage: the second-order scheme (cell-mean sqrt(P), face stress "
                        "ratio), from the nodal solution")
    X = prev.X.copy()
    if prev.problem is not None:
        prev.problem.release_assembly()
    problem = strategy.problem(scene, prev.grid, mms=mms)
    sol = strategy.solve_level(problem, X, verbose, allow_continuation=False,
                               run=Run(accept_plain=False))
    sol.log.continuation = prev.continuation
    sol = replace(sol, nodal_X=prev.X, reason=sol.reason if sol.converged else sol.reason
                  + " (in the last stage: the second-order scheme from the nodal solution)")
    return sol, stage_record(sol, prev.grid.H, [g.dx, g.dz], **own_scheme(scene))


def _deep_tail(problem: HeapFlowProblem, cfg) -> bool:
    """Whether a cold start from the column guess takes ``pseudo_transient.DEEP_TAIL_RULE``:
    with ``-ngf_deep_tail_rule``, the non-local law and the centre-drag column (the rule was
    measured from it: not with ``-ngf_guess_drag``, nor for the retries' guesses,
    ``Strategy._retry_guesses``), where that column's tail reaches its floor."""
    return cfg.deep_tail_rule and not problem.eliminate_g and cfg.guess_drag is None \
        and tail_reaches_floor(problem, None, cfg.initial_guess, cfg.guess_floor)


def _stage_start(problem, prev: Solution | None, X0, mms, cfg, floor: float) -> PETSc.Vec:
    """The start of a stage: the previous stage's solution extended in depth or interpolated
    to this grid, a given start, the manufactured solution's guess, or the column guess
    (``-ngf_guess_drag``, its tail floored at ``floor``, ``-ngf_start_perturbation``)."""
    grid = problem.grid
    start = None if prev is None else prev.start_state
    if prev is not None and prev.grid.H < grid.H:
        return make_feasible(problem, extend_depth(prev.grid, start, grid))
    if prev is not None:
        return make_feasible(problem, prolong(prev.grid, start, grid))
    if X0 is not None:
        return X0.copy()
    if mms is not None:
        from .mms import initial_guess as mms_guess
        return mms_guess(mms, grid)
    X = initial_guess(problem, drag_factor=cfg.guess_drag, floor=floor, kind=cfg.initial_guess)
    return perturb(problem.grid, X, cfg.start_perturbation)


def scene_grid(scene: Scene, H: float, dx: float, dz: float, comm=None, mms=None) -> Grid:
    """The grid of one solve stage: the half width (``Grid.mirror``) where the scene allows it
    (``geometry.symmetry = "auto"``, W/dx even; not for manufactured solutions, which need not
    be symmetric), else the full width."""
    W = scene.geometry.W
    mirror = mms is None and half_width(scene.geometry.symmetry, W, dx)
    return create_grid(W, H, dx, dz, comm=comm, mirror=mirror)


def intermediate_rtol(cfg) -> float:
    """The pointwise tolerance of a stage whose solution only starts the next one
    (``-ngf_intermediate_rtol``, default 3e-3; never tighter than the scene's own
    ``pointwise_rtol``). 3e-3 is a tenth of the pointwise error with which the next stage
    starts anyway: 2.8e-2 for the cell-mean stage from the converged nodal solution (W = 142,
    H = 140, 1 d), 0.175 for a grid interpolated from the next coarser one
    (``runs/bench/results/refine_start.md``; 0.45 with the surface extension before).
    Converging those stages to the scene's 1e-9 instead only adds their last quadratic
    Newton steps, for the same final solution (``runs/bench/early_stops.py``)."""
    return max(cfg.intermediate_rtol, cfg.pointwise_rtol)


LINESEARCH_PLAIN_ON_REFINED = False
"""Whether the two-merit line search (``MeritLineSearch._backtrack``) also accepts steps by the
plain norm on a stage started from a coarser or shallower solution. A cold start misses the
flowing layer by O(1), which the plain norm measures (W = 19, 1 d: 10 Newton iterations with
both merits, 32 with the scaled one alone); an interpolated start is already close there and
wrong only in the tail rows, which only the scaled merit sees: W = 142, H = 140, 0.5 d from
1 d took 23 iterations with both merits (steps accepted by the plain norm broke the tail, and
the Newton phase fell back to PTC) and 11 with the scaled merit alone."""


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
    if mode == "none" or g.H <= FIRST_DEPTH:
        return [g.H]
    if mode == "always":
        return depth_steps(g.H, dz)
    drag = kind_of(scene.effects.walls).column_drag(scene.effects.mu_w, m.mu_s, g.W,
                                                    factor=DEPTH_PLAN_DRAG)
    z = (np.arange(int(round(g.H / dz))) + 0.5) * dz
    v, _ = column_profile(z, dz, g.H, scene.theta, m, wall_drag=drag)
    first = max(FIRST_DEPTH, 2.0 * flowing_depth(z, v, g.H))
    if g.H < DEPTH_RATIO * first:
        return [g.H]
    return depth_steps(g.H, dz, first=first)


def failure_message(sol: Solution) -> str:
    """Why a solve did not converge: where the worst row sits, the likely cause, what to try.

    Collective (every rank must call it)."""
    if sol.dynamic is not None:     # the TS run ended, but not steady (dynamic.STEADY_RATE)
        return f"the dynamic form did not reach a steady state: {sol.reason}"
    msg = (f"the steady solve did not converge ({sol.reason} after {sol.snes_its} Newton "
           f"iterations, pointwise residual {sol.pointwise_error:.2e})")
    if sol.factor_error:      # a linear-algebra failure, not the discretisation's
        return (f"{msg}: {sol.factor_error}, also with -mat_mumps_icntl_14 "
                f"{MUMPS_WORKSPACE_RETRIES[-1]}; try a larger -mat_mumps_icntl_14 (the "
                f"multigrid's coarsest level: -gmg_{COARSE_FACTOR_PREFIX}mat_mumps_icntl_14), "
                "another rank count, or solver.preset = 'mg'")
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
    if kind_of(sc.effects.walls).pins_velocity:
        hints.append("no-slip walls carry a shear band of width about A d and a corner "
                     "singularity at the free surface (docs/robustness.md): a known hard case")
    if not hints:
        hints.append("try -ngf_precheck_monitor -snes_linesearch_monitor, or -ngf_max_it")
    return msg + ". " + "; ".join(hints)
