"""The result of a solve: the state, how it was reached, and why it stopped.

:class:`Solution` is what every solve returns (``ngfpetsc.solver.solve``, one Newton phase of
``ngfpetsc.newton``, a time integration of ``ngfpetsc.dynamic``): the state X on its grid, the
problem whose equations it solves, the convergence verdict with PETSc's reason, the iteration
counts, and the record of the stages and phases that led to it.
"""
from __future__ import annotations

from dataclasses import dataclass, field

from petsc4py import PETSc

from .grid import V, Grid, gather_fields
from .problem import HeapFlowProblem
from .quantities import flow_rate as flow_rate_of
from .scene import Scene

def _names(enum) -> dict:
    """{code: name} of a petsc4py enumeration class (``PETSc.SNES.ConvergedReason``, ...)."""
    return {getattr(enum, k): k for k in dir(enum)
            if not k.startswith("_") and isinstance(getattr(enum, k), int)}


_REASONS = _names(PETSc.SNES.ConvergedReason)
_TS_REASONS = _names(PETSc.TS.ConvergedReason)


def ts_reason_name(code: int) -> str:
    """PETSc's name of a TS converged reason (the number if it has none)."""
    return _TS_REASONS.get(code, str(code))


POINTWISE = "CONVERGED_POINTWISE"
"""The reason of a solve that passed ngfpetsc's pointwise test (``newton.ConvergenceTest``
returns PETSc's CONVERGED_FNORM_RELATIVE for it, which names a test that is not run)."""


def reason_name(code: int) -> str:
    """PETSc's name of a SNES converged reason (the number if it has none), with
    :data:`POINTWISE` for the code of ngfpetsc's pointwise test."""
    if code == PETSc.SNES.ConvergedReason.CONVERGED_FNORM_RELATIVE:
        return POINTWISE
    return _REASONS.get(code, str(code))


MUMPS_MEANING = {-8: "integer workspace too small", -9: "real workspace too small",
                 -10: "numerically singular matrix", -13: "memory allocation failed",
                 -11: "real workspace too small for the solution",
                 -12: "real workspace too small for the iterative refinement",
                 -14: "integer workspace too small for the solution",
                 -15: "integer workspace too small for the iterative refinement",
                 -17: "internal send buffer too small", -20: "internal receive buffer too small"}
"""INFOG(1) codes of MUMPS that a failed solve reports in words."""


@dataclass
class SolveLog:
    """How a solve reached its state: iterations, time, and the record of its phases and
    stages. Written by whoever runs the solve (one SNES run in ``newton``; the strategy's
    retries and continuations prepend their earlier attempts, :meth:`absorb`; the solver
    adds the stages); :class:`Solution` only reads it. ``snes_its`` / ``ksp_its`` count this
    solve, the ``*_total`` fields every stage of ``levels``; ``history`` holds one entry per
    Newton step (residual norms, pointwise error, cumulative Krylov iterations)."""
    snes_its: int = 0
    ksp_its: int = 0
    wall_time_s: float = 0.0
    history: list = field(default_factory=list)
    phases: list = field(default_factory=list)
    continuation: list = field(default_factory=list)
    levels: list = field(default_factory=list)
    snes_its_total: int = 0
    ksp_its_total: int = 0

    def absorb(self, earlier: "SolveLog") -> None:
        """Prepend the iterations, phases and history of an ``earlier`` attempt."""
        self.snes_its += earlier.snes_its
        self.ksp_its += earlier.ksp_its
        self.phases = earlier.phases + self.phases
        self.history = earlier.history + self.history


@dataclass(frozen=True)
class Solution:
    """A solve's outcome, frozen: the state ``X`` (ell, ln g) on ``grid`` (None when
    ``static``: tan(theta) <= mu_s, nothing flows; or when the attempt's state was discarded),
    the equations it solves (``scene``, ``problem``) and the verdict (``converged``,
    ``reason``). A changed verdict or state is a new record (``dataclasses.replace``); the
    bookkeeping lives in ``log`` (:class:`SolveLog`), whose fields read through as
    ``snes_its``, ``phases``, ``levels``, ...

    Ownership: a Solution owns ``X`` and ``nodal_X``; the solver destroys the state of an
    attempt it abandons only after making a record without it. A record made from another by
    ``replace`` shares its ``log`` (the same solve's bookkeeping): the earlier record is
    discarded, never absorbed into the new one. The results of flow-rate
    control (``control``), of the dynamic form's time integration (``dynamic``) and of the
    grid-error estimate (``error_estimate``) are set once, by those, when they make the
    record they return."""
    scene: Scene
    grid: Grid
    X: PETSc.Vec | None
    problem: HeapFlowProblem | None
    converged: bool
    reason: str
    pointwise_error: float = 0.0
    static: bool = False
    options: dict = field(default_factory=dict)
    factor_code: int = 0     # MUMPS INFOG(1) of a failed factorisation (0: none failed)
    nodal_X: PETSc.Vec | None = None
    """The nodal scheme's solution on the same grid that the second-order stage started from
    (``solver._finish_second_order``): the start of finer grids and of warm starts
    (:attr:`start_state`), which the second-order state is not (W = 142, H = 140, 0.5 d from
    the interpolated cell-mean 1 d solution: 96 Newton iterations on the nodal stage, from
    the nodal one 11, runs/accuracy/results/cell_mean_stage_w142.md). None where the scene's
    grid went straight to the second-order equations (``solver._run_stages``): then finer
    grids and warm starts start from X (``solver.solve(starts_others=True)`` keeps one)."""
    control: dict | None = None
    """Flow-rate control's search (``flow_control``)."""
    dynamic: dict | None = None
    """The dynamic form's time integration (``dynamic``)."""
    error_estimate: dict | None = None
    """Grid-error estimates of the reported quantities (``ngfpetsc.error_estimate``)."""
    log: SolveLog = field(default_factory=SolveLog)

    snes_its = property(lambda self: self.log.snes_its)
    ksp_its = property(lambda self: self.log.ksp_its)
    wall_time_s = property(lambda self: self.log.wall_time_s)
    history = property(lambda self: self.log.history)
    phases = property(lambda self: self.log.phases)
    continuation = property(lambda self: self.log.continuation)
    levels = property(lambda self: self.log.levels)
    snes_its_total = property(lambda self: self.log.snes_its_total)
    ksp_its_total = property(lambda self: self.log.ksp_its_total)

    @property
    def start_state(self) -> PETSc.Vec:
        """What a solve at a nearby angle or parameter (``solver.solve(X0=...)``) or on a
        finer grid continues from: the nodal solution where there is one, else X. A warm
        start first solves the nodal equations; from the second-order state (face stress
        ratio) the W = 142, H = 140, 1 d sweep's warm start from 30 to 29.5 deg stalled in its
        PTC and fell back to a cold solve (163 Newton iterations, 36 s), from the nodal state
        it took 24 (3.1 s; one-off). A solve that went straight to the second-order
        equations has no nodal state: ``solver.solve(starts_others=True)`` keeps one."""
        return self.nodal_X if self.nodal_X is not None else self.X

    @property
    def state_is_result(self) -> bool:
        """Whether X is a state to report and write: a converged solve, or the dynamic form's
        state at t_end that is not steady yet (a transient at that time; its fields continue
        the integration, ``--initial``)."""
        return self.converged or bool(self.dynamic and self.dynamic.get("reached_t_end"))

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


def stage_record(sol: Solution, H: float, spacing: list, **extra) -> dict:
    """One entry of ``Solution.levels``: the grid, iterations and time of one solve stage."""
    return {"H": H, "spacing": spacing, "dofs": sol.grid.dofs, "snes_its": sol.snes_its,
            "ksp_its": sol.ksp_its, "ksp_per_step": ksp_per_step(sol.history),
            "converged": sol.converged, "pointwise_error": sol.pointwise_error,
            "wall_time_s": sol.wall_time_s, "phases": list(sol.phases), **extra}


def second_order(record: dict) -> bool:
    """Whether a stage record's equations were the second-order scheme (the record names the
    scene's own choices, ``solver.own_scheme``)."""
    return "source_sqrt_P" in record or "stress_ratio" in record


def stages_done(records: list) -> list[dict]:
    """The records of stages that count, without the attempts given up for another route
    (``abandoned``: a failed depth pass, a failed direct second-order attempt)."""
    return [r for r in records if not r.get("abandoned")]


def ksp_per_step(history: list) -> list[int]:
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


def phase_summary(phases: list) -> str:
    """The phases of one stage in a few words: ``newton 3 (failed), ptc 48``.

    >>> phase_summary([{"phase": "newton", "its": 3, "converged": False},
    ...                {"phase": "ptc", "its": 48, "converged": True, "walls": "snesvi"}])
    'newton 3 (failed), ptc [snesvi] 48'
    """
    words = []
    for p in phases:
        tags = [t for t in (
            p.get("walls"), "fluidity rows" if p.get("ptc_rows") == "fluidity" else None,
            f"drag {p['guess_drag']:g}" if "guess_drag" in p else None,
            f"theta {p['theta_deg']:g}" if "theta_deg" in p else None) if t]
        tag = f" [{', '.join(tags)}]" if tags else ""
        words.append(f"{p['phase']}{tag} {p['its']}" + ("" if p["converged"] else " (failed)"))
    return ", ".join(words)


def stage_summary(levels: list) -> str:
    """Every stage of a solve with its phases and time, for the final line:
    ``1 d: newton 3 (failed), ptc 48, 2.58 s; 0.5 d: newton 9, 2.11 s``."""
    out = []
    for lv in levels:
        dx, dz = lv["spacing"]
        grid = f"{dx:g} d" if dx == dz else f"{dx:g} x {dz:g} d"
        what = grid + (f", H = {lv['H']:g}" if lv["H"] != levels[-1]["H"] else "") + \
            (" 2nd order" if second_order(lv) else "") + \
            (f" eps {lv['local_eps']:.3g}" if "local_eps" in lv else "") + \
            (" warm" if lv.get("warm_start") else "") + \
            (" (given up)" if lv.get("abandoned") else "")
        out.append(f"{what}: {phase_summary(lv.get('phases', [])) or lv['snes_its']}, "
                   f"{lv['wall_time_s']:.2f} s")
    return "; ".join(out)
