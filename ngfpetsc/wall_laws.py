"""The kinds of side wall (``effects.walls``) as a registry: one :class:`WallKind` per kind
says what the scene checks, the column guess, the solver strategy and the reports need to
know of it; the residual and Jacobian terms of each kind are in ``wall_friction``
(:func:`ngfpetsc.wall_friction.wall_terms`).

======================  ==========  ============  ==============  ==========================
kind                    column drag stick / slip  v_wall pinned   iterates (``auto``)
======================  ==========  ============  ==============  ==========================
``friction`` (default)  mu_w        yes           no              physical
``frictionless``        0           no            no              physical
``no_slip``             mu_s        no            yes (v = 0)     extended
======================  ==========  ============  ==============  ==========================

A new kind: an entry in :data:`KINDS` and its terms in ``wall_friction.wall_terms``.
PETSc-free, like ``scene`` (which reads it before PETSc is initialised).

>>> kind_of("friction").stick_slip, kind_of("no_slip").pins_velocity
(True, True)
>>> sorted(KINDS)
['friction', 'frictionless', 'no_slip']
"""
from __future__ import annotations

from dataclasses import dataclass

DEPTH_PLAN_DRAG = 0.6
"""The share of the friction walls' drag mu_w / W that the width-averaged column carries
where it only estimates the flow (``solver.depth_plan``, ``flow_control.estimate_angle``):
with it the column's Q* matched the 2-D solver's within 2x from W = 19 to 142 (the full
drag under-predicts wide channels, whose centre feels only part of the walls' drag). The
cold start's guess uses the centre's share instead (``column.centre_drag_factor``)."""


@dataclass(frozen=True)
class WallKind:
    """Everything about one kind of side wall that is not a residual term."""

    name: str
    stick_slip: bool
    """Coulomb friction with the exact stick/slip complementarity: the bound v_wall >= 0
    (SNESVI or the semismooth rows), the merit's satisfied-row mask and the snapping to the
    bound, the column start's PTC, the guess retries after a failed cold start, and the
    stick/slip record of each wall in summary.json."""
    pins_velocity: bool
    """The wall velocity rows are replaced by v_wall = 0 (no slip)."""
    takes_friction_coefficient: bool
    """``effects.mu_w`` (and ``effects.wall_law``) apply to this kind."""
    extended_iterates: bool
    """``solver.iterates = "auto"`` drops the check mu < mu_2 of every iterate: the no-slip
    wall's shear band and its corner with the free surface push mu towards mu_2."""
    drag_of_guess: str
    """The wall drag coefficient of the width-averaged column (``wall_drag`` = it / W):
    "mu_w" (times a drag factor), "none" or "mu_s" (the no-slip wall holds the material at
    its yield stress ratio)."""
    caveat: str | None = None
    """What a run with this kind is warned of (the command line prints it)."""

    @property
    def iterates(self) -> str:
        """The pre-check's rule for trial points with ``solver.iterates = "auto"``."""
        return "extended" if self.extended_iterates else "physical"

    def column_drag(self, mu_w: float | None, mu_s: float, W: float,
                    factor: float = 1.0) -> float:
        """The wall drag per unit depth of the width-averaged column (``column_profile``'s
        ``wall_drag``, mu(z) = tan(theta) - wall_drag z): ``factor`` mu_w / W for friction,
        0 frictionless, mu_s / W for no slip.

        >>> KINDS["friction"].column_drag(0.32, 0.38, 16.0, factor=0.5)
        0.01
        >>> KINDS["no_slip"].column_drag(None, 0.4, 2.0)
        0.2
        """
        if self.drag_of_guess == "mu_w":
            return mu_w * factor / W
        return (mu_s if self.drag_of_guess == "mu_s" else 0.0) / W


KINDS = {
    "friction": WallKind("friction", stick_slip=True, pins_velocity=False,
                         takes_friction_coefficient=True, extended_iterates=False,
                         drag_of_guess="mu_w"),
    "frictionless": WallKind("frictionless", stick_slip=False, pins_velocity=False,
                             takes_friction_coefficient=False, extended_iterates=False,
                             drag_of_guess="none"),
    "no_slip": WallKind("no_slip", stick_slip=False, pins_velocity=True,
                        takes_friction_coefficient=False, extended_iterates=True,
                        drag_of_guess="mu_s", caveat=(
                            "no-slip walls meet the free surface in a singular corner (the "
                            "pressure, and with it the wall stress, vanishes there): the "
                            "solution does not converge with the grid, Q* grows as the "
                            "spacing falls (docs/model.md; runs/validation/no_slip_grid.py)")),
}
"""The wall kinds by their ``effects.walls`` name."""


def kind_of(walls: str) -> WallKind:
    """The registry entry of ``effects.walls``."""
    return KINDS[walls]
