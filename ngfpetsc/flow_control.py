"""Flow-rate control: find the inclination theta at which the steady flow carries a target Q*.

Q*(theta) increases monotonically from 0 at tan(theta) = mu_s (no flow) to the steepest steady
flow, tan(theta) -> mu_2. The search

1. brackets the target in steps of 0.5 deg from a first estimate (:func:`estimate_angle`, the
   width-averaged column with 0.6 of the wall drag, which matched the 2-D Q* within 2x from
   W = 19 to 142), up or down as Q* says, each solve warm-started from the previous one on the
   scene's grid; it stops with a clear error when even the steepest angle allowed
   (tan(theta) = mu_s + 0.9 (mu_2 - mu_s)) falls short;
2. refines by the Illinois variant of regula falsi on ln Q*(theta) (superlinear, never leaves
   the bracket), until |Q* / target - 1| < rtol (default 1e-4).

When the scene's grid has coarser grid-sequence levels (spacing below 1 d), the whole search is
first run on the coarsest level (1 d; a cold W = 142, H = 140 solve there costs about half of
one at 0.5 d, runs/bench/results/stages.md), and the scene's grid then starts from that angle
with secant steps on ln Q*(theta), the first using the coarse slope: Q* on the two grids differs
by a few per cent at fixed angle but the slope d ln Q*/d theta hardly at all, so two or three
fine solves usually suffice. Any trouble there (a step leaving the allowed range, no convergence
in ``FINE_SECANT_STEPS``) falls back to the bracketing search in 0.1 deg steps from the best
fine angle.

The result is the Solution at the final angle, with ``control`` = {Q_star_target, theta_deg,
iterations, history} attached; each entry of ``history`` is one solve of the search: its angle,
Q*, grid, Newton steps, time and ``stages``, every stage with its phases as on the final line
(``solution.stage_summary``: ``1 d: ptc 20, 1.04 s; 1 d 2nd order: newton 4, 0.30 s``).
"""
from __future__ import annotations

import math
from dataclasses import replace

from petsc4py import PETSc

from . import config
from .column import NoFlowError
from .scene import Scene
from .sequencing import levels
from .solution import Solution, stage_summary
from .solver import solve
from .wall_laws import DEPTH_PLAN_DRAG, kind_of

FINE_SECANT_STEPS = 6


STEEPEST_SHARE = 0.9
"""The search for a target Q* stays below tan(theta) = mu_s + STEEPEST_SHARE (mu_2 - mu_s):
towards mu_2 the steady flow rate grows without bound (``column.require_steady_flow``)."""


def angle_range(m) -> tuple[float, float]:
    """(yield angle, steepest angle searched) in deg: tan = mu_s and
    mu_s + STEEPEST_SHARE (mu_2 - mu_s)."""
    return (math.degrees(math.atan(m.mu_s)),
            math.degrees(math.atan(m.mu_s + STEEPEST_SHARE * (m.mu_2 - m.mu_s))))


def estimate_angle(scene: Scene, target: float, drag_factor: float = DEPTH_PLAN_DRAG) -> float:
    """Angle (deg) at which the width-averaged column carries Q* = target (bisection; cheap).

    >>> from ngfpetsc.scene import scene_from_dict
    >>> sc = scene_from_dict({"geometry": {"W": 19.0, "H": 20.0, "spacing": 0.5},
    ...                       "control": {"Q_star": 4.4}})
    >>> 24.0 < estimate_angle(sc, 4.4) < 28.0      # the 2-D solver: 4.46 at 26.1 deg
    True
    """
    import numpy as np
    from .column import column_profile
    g, m = scene.geometry, scene.material
    drag = kind_of(scene.effects.walls).column_drag(scene.effects.mu_w, m.mu_s, g.W,
                                                    factor=drag_factor)
    dz = min(g.dz, 0.25)
    z = (np.arange(int(round(g.H / dz))) + 0.5) * dz
    lo, hi = angle_range(m)
    lo += 1e-3
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        v, _ = column_profile(z, dz, g.H, math.radians(mid), m, wall_drag=drag)
        if v.sum() * dz < target:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def solve_flow_rate(scene: Scene, rtol: float = 1e-4, max_solves: int = 40,
                    verbose: bool = True, comm=None) -> Solution:
    """Solve ``scene`` (which names control.Q_star) for the angle that gives that Q*
    (``comm``: the communicator of every solve, default PETSc's world)."""
    g = scene.geometry
    plan = levels(g.W, g.H, g.dx, g.dz, coarsest=1.0)
    history: list = []
    result = None
    sequence = config.read(scene.solver).grid_sequence     # scene < -ngf_grid_sequence
    if len(plan) > 1 and sequence == "auto":
        coarse = scene.replace(**{"geometry.spacing": list(plan[0])})
        if verbose:
            PETSc.Sys.Print(f"  flow-rate control: search on the {plan[0][0]:g} x "
                            f"{plan[0][1]:g} d grid first")
        b = _bracket_search(coarse, max(rtol, 1e-3), max_solves, history, verbose, comm=comm)
        slope = _slope(history)
        theta = b[0]
        if b[2] is not None and slope > 0:          # (nan fails the test too)
            result = _secant(scene, theta, slope, rtol, history, verbose, coarse=b[2],
                             comm=comm)
            fine = [h for h in history if h["spacing"] == [g.dx, g.dz]]
            if result is None and fine:             # fall back from the best fine angle
                theta = min(fine, key=lambda h: abs(math.log(max(h["Q_star"], 1e-300)
                                                             / scene.Q_star)))["theta_deg"]
            if result is None:
                result = _bracket_search(scene, rtol, max_solves, history, verbose,
                                         theta=theta, step=0.1, comm=comm)
    if result is None:
        result = _bracket_search(scene, rtol, max_solves, history, verbose, comm=comm)
    return _finish(scene, result, rtol, history)


def _evaluate(scene: Scene, theta_deg: float, history: list, verbose: bool, X0=None,
              coarse=None, comm=None):
    target = scene.Q_star
    sol = solve(scene.at_angle(theta_deg), X0=X0, verbose=False, coarse=coarse, comm=comm,
                starts_others=True)
    if not sol.converged:
        msg = (f"control.Q_star: the solve at theta = {theta_deg:.4f} deg did not converge "
               f"({sol.reason}) while searching for Q* = {target:g}")
        flowing = [h for h in history if h["Q_star"] > 0]
        if flowing:
            low = min(flowing, key=lambda h: h["Q_star"])
            msg += (f"; the smallest Q* reached is {low['Q_star']:.3g} (theta = "
                    f"{low['theta_deg']:.4f} deg, {low['spacing'][0]:g} d grid)")
            if target < low["Q_star"]:
                yield_deg = angle_range(scene.material)[0]
                msg += (f": the target lies below it, within {theta_deg - yield_deg:.3g} deg of "
                        f"the yield angle ({yield_deg:.4f} deg, tan = mu_s), where the whole "
                        "layer creeps and the solver does not converge on this grid")
        raise NoFlowError(msg)
    q = sol.flow_rate()
    g = scene.geometry
    history.append({"theta_deg": theta_deg, "Q_star": q, "snes_its": sol.snes_its_total,
                    "spacing": [g.dx, g.dz], "wall_time_s": sol.wall_time_s,
                    "stages": stage_summary(sol.levels)})
    if verbose:
        PETSc.Sys.Print(f"  flow-rate control: theta = {theta_deg:.6f} deg -> Q* = {q:.6g} "
                        f"(target {target:g}, grid {g.dx:g} d, {sol.wall_time_s:.1f} s)")
    return sol, q


def _slope(history: list) -> float:
    """d ln Q* / d theta from the last two points of a search (nan if there are not two)."""
    pts = [h for h in history if h["Q_star"] > 0][-2:]
    if len(pts) < 2 or pts[0]["theta_deg"] == pts[1]["theta_deg"]:
        return math.nan
    return (math.log(pts[1]["Q_star"]) - math.log(pts[0]["Q_star"])) / \
        (pts[1]["theta_deg"] - pts[0]["theta_deg"])


def _secant(scene: Scene, theta: float, slope: float, rtol: float, history: list,
            verbose: bool, coarse: Solution | None = None, comm=None):
    """Secant steps on ln(Q*/target) from a coarse-grid angle and slope; None on trouble.

    ``coarse``: the coarse-grid solution at ``theta``, from which the first solve starts
    (``solver.solve(coarse=...)``; a cold start would solve the coarse grid again, 86 s of a
    W = 142, H = 140, 0.5 d search of 170 to 230 s)."""
    target = scene.Q_star
    lo, hi = angle_range(scene.material)
    sol = None
    prev = None
    for _ in range(FINE_SECANT_STEPS):
        try:
            sol, q = _evaluate(scene, theta, history, verbose,
                               X0=None if sol is None else sol.start_state,
                               coarse=coarse if sol is None else None, comm=comm)
        except NoFlowError:
            return None
        f = math.log(q / target) if q > 0 else -10.0
        if abs(q / target - 1.0) < rtol:
            return (theta, q, sol)
        if prev is not None and theta != prev[0]:
            slope = (f - prev[1]) / (theta - prev[0])
        if not slope > 0:
            return None
        prev = (theta, f)
        theta = theta - max(min(f / slope, 1.0), -1.0)
        if not lo < theta < hi:
            return None
    return None


def _finish(scene: Scene, b, rtol: float, history: list) -> Solution:
    target = scene.Q_star
    final = b[2]
    verdict = {}
    if abs(b[1] / target - 1.0) >= rtol:
        verdict = {"converged": False, "reason": "FLOW_RATE_NOT_REACHED (|Q*/target - 1| = "
                   f"{abs(b[1] / target - 1):.2e})"}
    g = scene.geometry
    fine = [h for h in history if h["spacing"] == [g.dx, g.dz]]
    control = {"Q_star_target": target, "theta_deg": b[0], "iterations": len(history),
               "solves_on_scene_grid": len(fine), "rtol": rtol,
               "snes_its_total": sum(h["snes_its"] for h in history),
               "wall_time_s": sum(h["wall_time_s"] for h in history), "history": history}
    return replace(final, scene=scene.at_angle(b[0]), control=control, **verdict)


def _bracket_search(scene: Scene, rtol: float, max_solves: int, history: list, verbose: bool,
                    theta: float | None = None, step: float = 0.5, comm=None):
    """Steps 1 and 2 of the module docstring on the scene's grid; returns (theta, Q*, sol)."""
    target = scene.Q_star
    lo_deg, hi_cap = angle_range(scene.material)
    n0 = len(history)

    def evaluate(theta_deg, X0=None):
        return _evaluate(scene, theta_deg, history, verbose, X0=X0, comm=comm)

    # 1. bracket from the column estimate, in steps towards the target
    if theta is None:
        theta = estimate_angle(scene, target)
    theta = min(max(theta, lo_deg + step), hi_cap)
    sol, q = evaluate(theta)
    direction = 1.0 if q < target else -1.0
    a = b = None                       # (theta, Q, solution) with Q < target, Q >= target
    while True:
        if q < target:
            a = (theta, q, sol)
        else:
            b = (theta, q, sol)
        if a is not None and b is not None:
            break
        if direction > 0 and theta >= hi_cap:
            raise NoFlowError(f"control.Q_star: no steady flow carries Q* = {target:g}; the "
                              f"steepest angle tried, {hi_cap:.3f} deg, gives Q* = {q:.4g}")
        if direction < 0 and theta - step <= lo_deg:
            a = (lo_deg, 0.0, None)     # yield: Q = 0
            break
        if len(history) - n0 >= max_solves:
            break
        theta = min(theta + direction * step, hi_cap)
        sol, q = evaluate(theta, X0=sol.start_state)
    if b is None:
        b = (theta, q, sol)
    if a is None:
        a = (lo_deg, 0.0, None)
    # 2. Illinois regula falsi on f = ln(Q / target); a point at yield (Q = 0) counts as f = -10
    def f(p):
        return math.log(p[1] / target) if p[1] > 0 else -10.0

    fa, fb = f(a), f(b)
    while abs(b[1] / target - 1.0) >= rtol and len(history) - n0 < max_solves:
        theta = b[0] - fb * (b[0] - a[0]) / (fb - fa)
        warm = b if a[2] is None or abs(theta - b[0]) < abs(theta - a[0]) else a
        sol, q = evaluate(theta, X0=warm[2].start_state)
        c = (theta, q, sol)
        fc = f(c)
        if fc * fb < 0:
            a, fa = b, fb          # the root lies between c and the old b
        else:
            fa *= 0.5              # Illinois: keep the stale end but halve its weight
        b, fb = c, fc
    return b
