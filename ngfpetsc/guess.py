"""Starting states of a cold solve, and the repair that keeps any start inside the domain.

The guess is built from the x-invariant column (``ngfpetsc.column``): exact for frictionless
walls, the width-averaged column with the wall drag for friction walls. :func:`make_feasible`
raises g where a start (a guess, or a solution interpolated from a coarser grid) would put the
stress ratio at or above mu_2, outside the residual's domain.
"""
from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from .column import centre_drag_factor, column_profile
from .fluidity import smooth_excess
from .grid import G, V, fields_from_state, state_from_fields
from .problem import G_FLOOR, HeapFlowProblem
from .rheology import pressure
from .wall_laws import kind_of


def initial_guess(problem: HeapFlowProblem, drag_factor: float | None = None,
                  kind: str | None = None, floor: float = 1e-12) -> PETSc.Vec:
    """A guess inside the physical domain, built from the x-invariant column.

    * friction walls: the column with wall drag drag_factor mu_w / W (``column_profile``),
      by default (None) the share the centre of the channel carries,
      ``column.centre_drag_factor`` (0.71 at W = 19, 0.45 at W = 142, H = 140);
      ``ngfpetsc.strategy.GUESS_RETRIES`` tries other factors after a failure;
      frictionless: the exact column; no-slip: the column with drag mu_s / W times the
      parabola 4 x (W - x) / W^2, which vanishes on the walls;
    * then g is raised wherever the guess would have mu >= 0.95 mu_2 (and kept > 0), so the
      first residual is evaluated inside the domain.

    ``kind`` (default 'column'; the solver passes ``solver.initial_guess`` / -ngf_initial_guess
    from its configuration): 'column', or the deliberately poor 'uniform' and 'zero_velocity'
    starts of the robustness study (the retries always use 'column').
    ``floor``: g is kept above this fraction of its maximum (``-ngf_guess_floor``).
    """
    sc, gr = problem.scene, problem.grid
    walls = kind_of(sc.effects.walls)
    v1, g1 = _column(problem, drag_factor)
    # Floored (default 1e-12 max g; 1e-24 under the deep-tail rule, solver._run_stages): the
    # column's own tail is no better a start on the wide channels, whose wall column needs a
    # shallower flow instead (docs/numerics.md, "The cold start": no floor 31 / 37 / 41 Newton
    # steps on W = 142, floored at 1e-12 39 / 28 / 28, with the default pseudo-time rule).
    g1 = np.maximum(g1, max(floor * float(g1.max()), G_FLOOR))  # inside the domain
    X = gr.da.createGlobalVec()
    (xs, ys), (xm, ym) = gr.da.getCorners()
    a = X.getArray().reshape(ym, xm, 2)
    shape = np.ones(xm)
    if walls.pins_velocity:
        x = gr.x[xs:xs + xm]
        shape = 4.0 * x * (gr.W - x) / gr.W**2
    kind = kind or "column"
    if kind == "uniform":                  # robustness tests: no structure at all
        v1, g1 = np.full_like(v1, v1.mean()), np.full_like(g1, g1.mean())
    elif kind == "zero_velocity":
        v1 = np.zeros_like(v1)
    v = v1[ys:ys + ym, None] * shape[None, :]
    a[..., V], a[..., G] = state_from_fields(v, g1[ys:ys + ym, None] + 0.0 * v)
    return make_feasible(problem, X)


def _column(problem: HeapFlowProblem, drag_factor: float | None):
    """(v, g) of the column guess on the problem's z grid, before the floor
    (:func:`initial_guess`'s column, its wall drag and the local law's creep)."""
    sc, gr = problem.scene, problem.grid
    m, walls = sc.material, kind_of(sc.effects.walls)
    if walls.stick_slip and drag_factor is None:
        drag_factor = centre_drag_factor(gr.z, gr.dz, gr.H, sc.theta, m, gr.W, sc.effects.mu_w)
    drag = walls.column_drag(sc.effects.mu_w, m.mu_s, gr.W,
                             factor=1.0 if drag_factor is None else drag_factor)
    v1, g1 = column_profile(gr.z, gr.dz, gr.H, sc.theta, m, wall_drag=drag)
    if not g1.any():    # the drag stops the whole column (just above yield): no drag instead
        v1, g1 = column_profile(gr.z, gr.dz, gr.H, sc.theta, m)
    if sc.effects.rheology == "local":      # static zones: the regularised law's creep at mu = 0
        s_eps = smooth_excess(np.array(-m.mu_s), float(sc.effects.local_eps))[0]
        creep = (np.sqrt(pressure(m.phi, sc.theta, gr.z)) * m.I_0 * s_eps
                 / ((m.mu_s + s_eps) * m.mu_2))
        g1 = np.maximum(g1, creep)
    return v1, g1


def tail_reaches_floor(problem: HeapFlowProblem, drag_factor: float | None = None,
                       kind: str | None = None, floor: float = 1e-12) -> bool:
    """Whether the column guess's creeping tail falls below ``floor`` times its largest g
    somewhere, so that :func:`initial_guess` cuts it there (a uniform guess has no tail). Where
    it does, the cold start must close the gap between the floored tail and the solution's,
    at most one e-fold per pseudo-time step (docs/numerics.md, "The gap the cold start must
    close"), and ``pseudo_transient.DEEP_TAIL_RULE`` applies."""
    if (kind or "column") == "uniform":
        return False
    g1 = _column(problem, drag_factor)[1]
    return bool(g1.size) and bool(np.any(g1 < floor * float(g1.max())))


def perturb(grid, X: PETSc.Vec, rel: float) -> PETSc.Vec:
    """X multiplied in place by 1 + rel r, r in [-1, 1] a fixed pseudo-random number of each
    unknown's natural index (node j M + i, field), so the same on any number of ranks: a start
    that differs from the unperturbed one at the level of roundoff (``-ngf_start_perturbation``).
    """
    if rel == 0.0:
        return X
    (xs, ys), (xm, ym) = grid.da.getCorners()
    M = grid.da.getSizes()[0]
    node = (ys + np.arange(ym))[:, None] * M + (xs + np.arange(xm))[None, :]
    k = (2 * node[..., None] + np.arange(2)).ravel().astype(float)
    r = 2.0 * np.modf(np.abs(np.sin(k * 12.9898 + 78.233)) * 43758.5453)[0] - 1.0
    a = X.getArray()
    a *= 1.0 + rel * r
    return X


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

