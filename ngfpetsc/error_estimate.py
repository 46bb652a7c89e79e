"""A grid-error estimate for the reported numbers (``solver.error_estimate``, ``--error-estimate``).

The scene is solved again on the grids of spacing 2h and, where the grid sequence has it, 4h
(the doubling levels of ``sequencing.levels``, at most 1 d), each with the scene's own
equations to its own tolerance. For each reported quantity f (Q*, v_max, h, lambda, the depth
from which the walls stick) with values f_1 (h), f_2 (2h), f_3 (4h), Roache's grid-convergence
index of the fine value is (Roache, J. Fluids Eng. 116, 1994; ASME V&V 20)::

    abs = F_s |f_1 - f_2| / (2^p - 1),      rel = abs / |f_1|

* p observed, p = log2((f_3 - f_2) / (f_2 - f_1)), and F_s = 1.25 where the three values
  converge monotonically (the two differences of one sign) with 0.5 <= p <= 4;
* otherwise the scheme's design order (2; 1.5 with the nodal sqrt(P) of the source; 1 for the
  local law, whose velocity has kinks where the flow stops and at the edge of the sticking
  wall, resolved to O(h): observed 1.08 and 1.20 on the Fig. 2 scenes,
  runs/validation/results/local_grid.md) and F_s = 3: two grids only, or differences of
  opposite sign (oscillatory convergence: W = 19, H = 20, 28 deg has Q* errors in x and z of
  opposite sign, runs/accuracy/results/order_study.md).

The estimate costs the solves of the coarser grids: about a third of the scene's own solve.
"""
from __future__ import annotations

import math

from .scene import Scene
from .sequencing import levels

QUANTITIES = ("Q_star", "v_max", "h_flow", "lambda", "stick_depth")
LOCAL_ORDER = 1.0
"""The local law's design order: its velocity has kinks (where the flow stops, at the edge of
the sticking wall), resolved to O(h)."""
SAFETY_OBSERVED, SAFETY_DESIGN = 1.25, 3.0
ORDER_RANGE = (0.5, 4.0)


def design_order(scene: Scene) -> float:
    """The scheme's order for the scene's equations: 1 for the local law (its kinks), 1.5
    where the non-local source takes the nodal sqrt(P), else 2."""
    if scene.effects.rheology == "local":
        return LOCAL_ORDER
    return 1.5 if scene.solver.get("source_sqrt_P") == "node" else 2.0


def coarser_spacings(scene: Scene) -> list[tuple[float, float]]:
    """The spacings 2h and 4h of the scene's grid sequence (finest first; none on a grid
    with no doubling level at or below 1 d)."""
    g = scene.geometry
    seq = levels(g.W, g.H, g.dx, g.dz, coarsest=1.0)[::-1]
    out = []
    for k, (dx, dz) in enumerate(seq[1:3], start=1):
        if math.isclose(dx, g.dx * 2**k) and math.isclose(dz, g.dz * 2**k):
            out.append((dx, dz))
    return out


def richardson(values: list, design: float, ratio: float = 2.0) -> dict | None:
    """The grid-convergence index of ``values[0]`` from the values on grids of spacing h,
    r h (and r^2 h), r = ``ratio``: {abs, rel, order, order_source, safety_factor, values,
    limit}, ``limit`` the Richardson extrapolation f_1 + (f_1 - f_2) / (r^p - 1) with the
    order used (module docstring); None when a value is missing."""
    if not ratio > 1.0:
        raise ValueError(f"richardson: the refinement ratio {ratio!r} is not > 1")
    if len(values) < 2 or any(v is None or not math.isfinite(v) for v in values):
        return None
    f1, f2 = values[0], values[1]
    order, source, safety = design, "design", SAFETY_DESIGN
    if len(values) >= 3:
        d21, d32 = f1 - f2, f2 - values[2]
        if d21 != 0.0 and d32 != 0.0 and (d21 > 0) == (d32 > 0):
            p = math.log(d32 / d21) / math.log(ratio)
            if ORDER_RANGE[0] <= p <= ORDER_RANGE[1]:
                order, source, safety = p, "observed", SAFETY_OBSERVED
    step = (f1 - f2) / (ratio**order - 1.0)
    err = safety * abs(step)
    return {"abs": err, "rel": err / abs(f1) if f1 else None, "order": order,
            "order_source": source, "safety_factor": safety, "values": list(values),
            "limit": f1 + step}


def reported(data: dict) -> dict:
    """The quantities of :data:`QUANTITIES` from ``output.collect``'s record of one solve."""
    s = data["scalars"]
    walls = data.get("walls") or {}
    sticks = [w.get("stick_from_depth") for w in walls.values()] if walls else []
    sticks = [d for d in sticks if d is not None]
    return {"Q_star": s.get("Q_star"), "v_max": s.get("v_max"), "h_flow": s.get("h_flow"),
            "lambda": s.get("lambda"), "stick_depth": min(sticks) if sticks else None}


def estimate(scene: Scene, fine: dict, solve, collect, comm=None) -> dict:
    """The error estimate of the solved scene whose quantities are ``fine`` (:func:`reported`):
    ``solve(scene, coarse)`` solves each coarser grid, coarsest first, each finer one started
    from the one before (``coarse``; None for the first: the levels a cold solve would solve
    again), ``collect(solution)`` gathers its record (``output.collect``; collective, the
    record on rank 0). Returns {quantity: richardson record or None, "spacings": [...],
    "design_order": p_d}, or {"unavailable": why}."""
    spacings = coarser_spacings(scene)
    if not spacings:
        return {"unavailable": "no coarser grid of spacing 2h at or below 1 d"}
    coarser, below = [], None
    for dx, dz in reversed(spacings):
        sol = solve(scene.replace(**{"geometry.spacing": [dx, dz]}), below)
        if not sol.converged:
            return {"unavailable": f"the {dx:g} x {dz:g} d grid did not converge ({sol.reason})"}
        data = collect(sol)
        coarser.insert(0, reported(data) if data is not None else None)
        below = sol
    rows = [fine] + coarser
    if comm is not None:
        rows = comm.bcast(rows if comm.Get_rank() == 0 else None, root=0)
    p_d = design_order(scene)
    out = {q: richardson([r[q] for r in rows], p_d) for q in QUANTITIES}
    out["spacings"] = [[scene.geometry.dx, scene.geometry.dz]] + [list(s) for s in spacings]
    out["design_order"] = p_d
    return out


def attach(sol, announce: bool = False):
    """``sol`` with its grid-error estimate (:func:`for_solution`, collective) where its scene
    asks for one (``solver.error_estimate``) and it is a converged steady solve; else ``sol``
    itself. ``announce``: say so first (the command line)."""
    if not (sol.converged and not sol.static and sol.scene.solver.get("error_estimate")):
        return sol
    from dataclasses import replace
    if announce:
        from petsc4py import PETSc
        PETSc.Sys.Print("ngfpetsc: error estimate: solving the grids of spacing 2h and 4h")
    return replace(sol, error_estimate=for_solution(sol))


def for_solution(sol) -> dict:
    """:func:`estimate` of a converged solve (collective), its coarser grids solved quietly
    with ``solver.solve``."""
    from .output import collect
    from .solver import solve
    comm = sol.grid.da.getComm()
    data = collect(sol)
    fine = reported(data) if data is not None else None
    # the local law's eps continuation starts at its first eps: a coarser solution at the
    # last eps is no start for it
    chain = sol.scene.effects.rheology != "local"
    return estimate(sol.scene, fine,
                    lambda sc, below: solve(sc, verbose=False, comm=comm,
                                            coarse=below if chain else None),
                    collect, comm=comm.tompi4py())


def plus_minus(value: float, record: dict | None) -> str:
    """``11.5352 +- 0.0009``: the value to the digits its error estimate leaves meaningful."""
    if not record:
        return f"{value:.6g}"
    err = record["abs"]
    if not err > 0.0:
        return f"{value:.6g} +- 0"
    digits = max(0, -int(math.floor(math.log10(err))))
    return f"{value:.{digits}f} +- {err:.1g}"
