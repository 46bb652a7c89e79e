"""Pseudo-transient continuation (PTC) for the steady NGF system.

Far from the solution (wide channels, where the column guess misses the 2-D stress field by
O(1)) Newton's direction is poor and every line search stalls. PTC (Kelley & Keyes, SIAM J.
Numer. Anal. 35, 1998) follows the pseudo-time flow ``V dx/dtau = -F(x)`` instead, one
linearly implicit Euler step per iteration::

    x_{k+1} = x_k - (J(x_k) + V / dtau_k)^{-1} F(x_k),      V = |diag J(x_k)|

(``rows = "all"``), or with V on the fluidity rows only (``rows = "fluidity"``, V = |diag J|
there and 0 on the momentum rows): the dynamic form's kind of relaxation, g evolving in
pseudo-time while v is quasi-static, solved exactly at each step. The strategy uses the
latter on a stage started from an interpolated solution, whose v is already close
(``Strategy._interpolated_start``), and the former on a cold start, whose momentum balance
itself must be relaxed (with the fluidity rows alone the cold W = 142, H = 140 start at 1 d
did not converge). Each step's linear system is J plus a diagonal, and on an interpolated
start the momentum rows' part of it is what defeats the multigrid: W = 142, H = 140,
22.94 deg, the 1 d solution interpolated to 0.5 d, dtau = 10, GMRES to 1e-4 with the
V-cycle gives a step 550 times the exact one in the max norm with the shift on all rows,
within 6.6e-6 of it with the shift on the fluidity rows alone (one-off).

The step is lengthened by switched evolution relaxation (SER)::

    dtau_k = dtau_{k-1} min(r^p, G)   (r > 1),   dtau_{k-1} r   (r <= 1),
    r = ||D F_{k-1}|| / ||D F_k||

(and, with ``late_min_growth`` = m > 0, from dtau = ``late_dtau`` on max(that factor, m), also
after a step that raised the residual: ``-ngf_ptc_late_min_growth``, off by default, its
counts chaotic in m: docs/numerics.md, "The cold start")

with D = 1 / (row sizes), so it turns into Newton's method (dtau -> infinity, quadratic
convergence) as the residual falls. p = 2 (``-ngf_ptc_power``), G uncapped by default
(``-ngf_ptc_max_growth``). p = 3 with G = 4 and the guess's tail floored at 1e-24 took the cold
W = 142, H = 140 level from 39 / 28-31 / 28-31 to 20 / 23-26 / 25-26 Newton steps (21.7 /
23.7 / 24 deg, six runs each), but doubled two cold starts of the robustness matrix, whose
guesses have no floored tail: it is the rule of the cold starts whose guess's tail reaches
its floor alone (:data:`DEEP_TAIL_RULE`; docs/numerics.md, "The cold start"; p = 3 uncapped
failed its PTC on W = 200, H = 60). The residual is not changed, only the Jacobian, so PTC
converges to the same discrete solution as Newton. ||D F|| is the row-scaled norm of
``HeapFlowProblem.pointwise_error``: the plain 2-norm would ignore the creeping tail.

>>> ser = SER(dtau=1.0, power=2.0)
>>> ser.update(4.0)          # first norm: nothing to compare with
1.0
>>> ser.update(2.0)          # residual halved: dtau grows by 2^2
4.0
>>> round(ser.shift, 3)
0.25
>>> ser.update(4.0)          # residual doubled: dtau shrinks by 2 (not 2^2)
2.0
>>> capped = SER(dtau=1.0, power=3.0, max_growth=4.0)
>>> capped.update(4.0), capped.update(2.0), capped.update(1.6)   # 2^3 = 8 capped at 4; 1.25^3
(1.0, 4.0, 7.8125)
>>> late = SER(dtau=1.0, power=3.0, max_growth=4.0, late_dtau=4.0, late_max_growth=16.0,
...            linear_step_dtau=64.0)
>>> late.update(8.0), late.update(4.0), late.update(1.0)   # 2^3 = 8 capped at 4; 4^3 = 64
(1.0, 4.0, 64.0)
>>> late.linear_step, late.linear_from       # dtau reached 64 after 2 steps: the 3rd is linear
(True, 2)
>>> floor = SER(dtau=1.0, power=3.0, late_dtau=4.0, late_min_growth=3.0)
>>> floor.update(4.0), floor.update(1.0), floor.update(2.0)   # 4^3 = 64; from 64: at least 3
(1.0, 64.0, 192.0)
"""
from __future__ import annotations

import math
from dataclasses import dataclass


DEEP_TAIL_RULE = {"ptc_power": 3.0, "ptc_max_growth": 4.0, "ptc_late_dtau": 300.0,
                  "ptc_late_max_growth": 16.0, "ptc_linear_step_dtau": 3000.0,
                  "guess_floor": 1e-24}
"""The pseudo-time rule of a cold start whose column guess's creeping tail reaches its floor
(``guess.tail_reaches_floor``, ``-ngf_deep_tail_rule``), in place of the solver
configuration's fields (``config.SolverConfig``) of the same names (``-ngf_<key>``; given,
they switch the rule off: ``config.read``): SER with p = 3, its growth per step capped at 4
while dtau < 300 and at 16 from there, the linear fluidity step (``grid.fluidity_falls_linearly``)
from dtau = 3000 on, from the guess floored at 1e-24. The floored tail lies 20 to 32 e-folds
above the solution's at the wall's floor node, which the default rule closes at about one
e-fold per step. Measured together (runs/stress/tail_floor.py, runs/bench/cold_start.py,
docs/numerics.md, "The cold start"): SER-3 capped at 4 alone took 8 of the 9 robustness-matrix
cases whose start reaches the floor to fewer Newton steps and none to more, and 7 of the 26
others to more, so it is not the rule everywhere; the late cap and the late linear step took
W = 142, H = 140 at 1 d from 20 / 22-26 / 25-26 to 19 / 19-21 / 20 steps (21.7 / 23.7 /
24 deg, 1 to 3 ranks and perturbed starts), where a cap of 16 from the first step cost
W = 19, H = 80 two steps (8 against 6) and the linear step from dtau = 300 failed PTC at
24 deg (also on 2 and 3 ranks at 23.7 deg, one-off). Measured from the centre-drag column
alone: not with ``-ngf_guess_drag``, nor for the retried guesses of a failed start."""


@dataclass
class SER:
    """Switched evolution relaxation controller of the pseudo-time step ``dtau``.

    ``dtau`` is in units of the Jacobian's diagonal (V = |diag J|): dtau = 1 weighs the
    pseudo-time term like the diagonal itself. ``max_dtau`` caps the growth (1e14: plain Newton
    to machine precision).
    """

    dtau: float = 1.0
    power: float = 2.0
    max_dtau: float = 1e14
    max_growth: float = math.inf
    """The largest factor by which one step lengthens dtau."""
    late_dtau: float = math.inf
    """From this dtau on, one step's largest factor is ``late_max_growth`` instead."""
    late_max_growth: float = math.inf
    """The largest factor from ``late_dtau`` on (inf: uncapped from there)."""
    late_min_growth: float = 0.0
    """The smallest factor from ``late_dtau`` on, also after a step that raised the residual
    (0: none, SER's own factor; above ``late_max_growth`` it wins over the cap)."""
    linear_step_dtau: float = math.inf
    """From this dtau on, the phase's steps move the fluidity linearly in (v, g)
    (:attr:`linear_step`, read by ``linesearch.MeritLineSearch``)."""
    updates: int = 0
    """Steps recorded so far (calls of :meth:`update` after the first norm)."""
    linear_from: int | None = None
    """Steps taken when dtau first reached ``linear_step_dtau``, so the next step was the first
    to move the fluidity linearly (None: not yet; a later fall of dtau below the threshold
    switches the linear step off again)."""
    last: float | None = None
    rows: str = "all"
    """Rows with the pseudo-time term: "all", or "fluidity" (the g rows only)."""

    def update(self, norm: float) -> float:
        """Record the scaled residual norm of the new iterate; returns the next dtau."""
        if self.last is not None and norm > 0:
            ratio = self.last / norm
            cap = self.late_max_growth if self.dtau >= self.late_dtau else self.max_growth
            growth = min(ratio ** self.power, cap) if ratio > 1.0 else ratio
            if self.dtau >= self.late_dtau:
                growth = max(growth, self.late_min_growth)
            self.dtau = min(self.dtau * growth, self.max_dtau)
            self.updates += 1
        self.last = norm
        if self.linear_from is None and self.linear_step:
            self.linear_from = self.updates
        return self.dtau

    @property
    def linear_step(self) -> bool:
        """Whether the next step moves the fluidity linearly (dtau >= ``linear_step_dtau``)."""
        return self.dtau >= self.linear_step_dtau

    @property
    def shift(self) -> float:
        """1 / dtau: the factor of |diag J| added to the Jacobian's diagonal."""
        return 1.0 / self.dtau


def shifted_jacobian(jacobian, ptc: SER):
    """A SNES Jacobian callback: ``jacobian``'s matrix plus the pseudo-time term V / dtau,
    V = |diag J| on the rows ``ptc.rows`` names (0 elsewhere), with dtau the controller's
    current step (``ptc.shift`` = 1 / dtau)."""
    from petsc4py import PETSc

    from .grid import V

    def shifted(snes, X, J, P):
        jacobian(snes, X, J, P)
        d = P.getDiagonal()
        d.abs()
        if ptc.rows == "fluidity":
            d.getArray()[V::2] = 0.0        # (ell, ln g) interleaved at each point
        d.scale(ptc.shift)
        P.setDiagonal(d, addv=PETSc.InsertMode.ADD_VALUES)
        d.destroy()
        if J.handle != P.handle:
            J.assemble()
    return shifted
