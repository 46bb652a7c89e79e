"""Side-wall laws for the velocity at x = 0 and x = W.

* ``friction``: Coulomb friction with constant mu_w, an exact complementarity solved by SNESVI.
  With the wall traction tau_w on the grains (opposing the motion)::

      v_wall >= 0,     mu_w P - tau_w >= 0,     v_wall (mu_w P - tau_w) = 0

  The wall row is the half-cell balance plus the full sliding traction, ``R_v += mu_w P dz``.
  In the VI convention (bound v >= 0, residual = gradient of dissipation) a slipping node has
  R_v = 0 and a sticking node (v = 0) R_v >= 0, and then tau_w = mu_w P - R_v / dz <= mu_w P.
  With the regularised local rheology the complementarity is replaced by the smooth
  ``regularised_coulomb`` (viscous below a slip velocity 100 local_eps^2, Coulomb above).
* ``frictionless``: tau_w = 0 (nothing to add: the half cell has no flux through the wall).
* ``no_slip``: v_wall = 0, imposed by replacing the wall rows with ``scale * ell``.

Rows that constrain the wall velocity are written in the stored unknown ell = v / g (same zero
set as v, since g > 0): ``scale * ell`` is linear in the unknowns, so a Newton step puts the
wall exactly on v = 0 even where g is 1e-40. See :func:`add_ell_row`.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np
from petsc4py import PETSc

from .assembly import Patch, JacobianCOO
from .grid import V
from .rheology import pressure
from .wall_laws import kind_of

WALL_CREEP_FACTOR = 100.0
"""The smoothed wall law of the local rheology is viscous below the slip velocity
delta = WALL_CREEP_FACTOR eps^2 (in sqrt(G d)). The regularised bulk creeps at about 2.5 eps^2
where it is rigid in the exact law (measured, W = 19, 0.25 d), so a wall next to rigid
material sits well inside the viscous branch (no degenerate stick/slip), and the wall's error
is O(eps^2) like the bulk's: delta = eps gave first-order convergence in eps and let the
stuck wall region slide at up to 1e-4."""


VI_ACTIVE_TOL = 1e-8
"""PETSc's reduced-space VI method (RSLS) calls a bounded unknown active when it lies within
1e-8 of its bound with a residual pushing outwards, and never moves it again."""


def held_active(ell: np.ndarray, R_v: np.ndarray) -> np.ndarray:
    """Wall nodes (their ell and v-row residuals) that RSLS holds as active although they are
    not on the bound, 0 < ell <= VI_ACTIVE_TOL with R_v > 0: the solver puts them exactly on
    it (``HeapFlowProblem.snap_to_bound``, the pre-check's ``_land_on_bound``)."""
    return (ell > 0) & (ell <= VI_ACTIVE_TOL) & (R_v > 0)


def wall_nodes(p: Patch) -> np.ndarray:
    """Owned nodes on either side wall."""
    return p.own[p.grid.is_wall(p.i[p.own])]


def add_ell_row(p: Patch, coo: JacobianCOO, rows: np.ndarray, nodes: np.ndarray, c: np.ndarray):
    """Jacobian of rows ``c * ell`` (c constant) in the physical columns the terms use.

    ell = v / g: d ell/dv = 1/g and d ell/dg = -ell/g, which ``CSRPattern.values`` turns
    into exactly d/d ell = 1, d/d ln g = 0.
    """
    from .grid import dv_dstate
    a, b = dv_dstate(p.ell[nodes], p.g[nodes])
    # the chain rule maps (x, y) in (d/dv, d/dg) to (a x, b x + g y): choose x = c/a, y = -b x/g
    x = c / a
    coo.add(rows, rows, x)
    coo.add(rows, rows + 1, -b * x / p.g[nodes])


@dataclass(frozen=True)
class FrictionLaw:
    """The wall friction coefficient as a function of the slip velocity v >= 0.

    ``constant`` (the paper's, default): mu_w. ``rate_dependent``::

        mu_w(v) = mu_w0 + (mu_w1 - mu_w0) v / (v + v0)

    the family of Artoni & Richard (Phys. Rev. Lett. 115, 2015; cited by the paper's section
    3.1 as what its constant mu_w idealises): the static value mu_w0 = ``effects.mu_w`` at
    v = 0, rising (or falling) to mu_w1 = ``effects.mu_w1`` when the wall slips much faster than
    v0 = ``effects.v_w0`` (in sqrt(G d)). Written with v / (v + v0) instead of
    1 / (1 + v0 / v) it is smooth through v = 0 with the finite slope (mu_w1 - mu_w0) / v0:
    no regularisation is needed, and at a sticking node (v = 0) the limit traction is
    mu_w0 P, so the stick/slip complementarity stays exact. mu_w1 = mu_w0 is the constant law.
    """
    mu_w: float
    mu_w1: float | None = None
    v0: float | None = None

    @property
    def rate_dependent(self) -> bool:
        return self.mu_w1 is not None

    @property
    def largest(self) -> float:
        """The largest coefficient mu_w(v) takes over v >= 0 (mu_w0 or mu_w1: the law is
        monotone in v)."""
        return max(self.mu_w, self.mu_w1) if self.rate_dependent else self.mu_w

    def coefficient(self, v: np.ndarray):
        """(mu_w(v), d mu_w / dv) at slip velocities v (v < 0, a linear solver's roundoff at a
        sticking node, counts as 0)."""
        if not self.rate_dependent:
            return np.full_like(v, self.mu_w, dtype=float), np.zeros_like(v, dtype=float)
        u = np.maximum(v, 0.0)
        d = self.mu_w1 - self.mu_w
        return self.mu_w + d * u / (u + self.v0), np.where(v > 0, d * self.v0 / (u + self.v0)**2,
                                                           d / self.v0)


def law_of(effects) -> FrictionLaw:
    """The friction law of a scene's [effects] (walls = "friction")."""
    if effects.wall_law == "rate_dependent":
        return FrictionLaw(effects.mu_w, effects.mu_w1, effects.v_w0)
    return FrictionLaw(effects.mu_w)


SLIDE_BLEND = 0.1
"""A friction wall's node takes its traction ratio mu_w fully where it slides by more than
this many cells' worth of the wall's shear, v > SLIDE_BLEND mu_w g dx (at a sliding wall
dv/dx = mu_w g); below, the stencil's ratio and mu_w are blended smoothly, so mu_x is C1 in
the state through v = 0 (:meth:`WallRatio.at`)."""


@dataclass(frozen=True)
class WallRatio:
    """The x component of the stress ratio at a wall node where the wall law fixes it.

    mu_x at a wall node is the wall traction over the pressure, tau_w / P (the x stress
    (P / g) dv/dx over P at the wall). Where the wall slides, the friction law gives it,
    tau_w = mu_w(v) P, so |mu_x| = mu_w(v); a frictionless wall has tau_w = 0 everywhere. A
    sticking node's traction is whatever holds it (below mu_w P), known only through the
    half-cell balance: there the stencil's one-sided difference stays
    (``assembly.PatchGeometry.stress_ratio_stencil``), and the two are blended over the
    slowest slides (:data:`SLIDE_BLEND`), where they differ by the stencil's O(dx^2) error.
    Used by the face form of the stress ratio (``assembly.Patch.stress_ratio``); ``law``
    None is the frictionless wall."""

    law: FrictionLaw | None

    def at(self, v: np.ndarray, g: np.ndarray, dx: float):
        """(s, m, dm/dv, ds/dv, ds/dg) at wall nodes of velocity v and fluidity g: the
        wall's mu_x is ``(1 - s) stencil + s sign m`` (sign +1 on x = 0, -1 on x = W;
        ``assembly.Patch.stress_ratio``), with m = mu_w(v) the traction ratio
        and s in [0, 1] its weight, the smoothstep 3 q^2 - 2 q^3 of
        q = v / (SLIDE_BLEND mu_w g dx) (0 for v <= 0, 1 from q = 1 on; mu_w the larger of a
        rate-dependent law's two values)."""
        if self.law is None:
            one, zero = np.ones_like(v), np.zeros_like(v)
            return one, zero, zero, zero, zero
        m, dm = self.law.coefficient(v)
        # a rate-dependent law may start from mu_w0 = 0: its larger value
        scale = SLIDE_BLEND * self.law.largest * g * dx
        q = np.clip(v / scale, 0.0, 1.0)
        s = q * q * (3.0 - 2.0 * q)
        ds_dq = 6.0 * q * (1.0 - q)
        return s, m, dm, ds_dq / scale, -ds_dq * q / g


def wall_ratio(effects, delta: float, mu_2: float) -> WallRatio | None:
    """What the scene's walls fix of mu_x at their nodes (:class:`WallRatio`): friction walls
    with the exact complementarity (``delta`` = 0) where they slide, frictionless walls
    everywhere; None for no-slip walls, the smoothed law (the local rheology's, which keeps
    the nodal stress ratio anyway) and friction the material cannot reach, mu_w >= mu_2 at
    any slip velocity: a wall with mu = |(mu_x, mu_z)| >= mu_w >= mu_2 at its nodes never
    slides in a solution, and a trial state that lets it slide would leave the physical
    domain mu < mu_2 at once."""
    kind = kind_of(effects.walls)
    if kind.pins_velocity:
        return None
    if not kind.stick_slip:
        return WallRatio(None)
    law = law_of(effects)
    if delta > 0.0 or law.largest >= mu_2:
        return None
    # mu_w = 0 at every slip velocity: no traction whether the wall slides or not
    return WallRatio(law) if law.largest > 0.0 else WallRatio(None)


def coulomb_traction(p: Patch, law: FrictionLaw, coo: JacobianCOO | None = None):
    """Sliding traction ``mu_w(v) P dz`` on each wall node (the constant law: no Jacobian
    entry; the rate-dependent one: d/dv = mu_w'(v) P dz)."""
    nodes = wall_nodes(p)
    if not law.rate_dependent:      # (the product in this order: bit for bit the old term)
        p.add_nodal(V, nodes, law.mu_w * p.P_node[nodes] * p.grid.dz)
        return
    mu, dmu = law.coefficient(p.v[nodes])
    p.add_nodal(V, nodes, mu * p.P_node[nodes] * p.grid.dz)
    if coo is not None:
        rows = 2 * nodes + V
        coo.add(rows, rows, dmu * p.P_node[nodes] * p.grid.dz)


def regularised_coulomb(p: Patch, law: FrictionLaw, delta: float,
                        coo: JacobianCOO | None = None):
    """Smoothed Coulomb traction ``mu_w P dz v / sqrt(v^2 + delta^2)`` on each wall node.

    ``law``: the friction coefficient, constant or rate dependent (:class:`FrictionLaw`).
    Used with the local rheology, whose rigid zones make the exact complementarity degenerate:
    below the flow cut-off the regularised bulk creeps (v ~ eps^2) and the wall there sits at
    v ~ 0 *and* at the traction limit mu_w P at once, so the stick/slip set is undetermined
    and Newton converges linearly at best (measured: steps of 0.01, stalls at eps ~ 1e-3 on
    0.25 d). Here the wall slips viscously below the velocity ``delta`` and by Coulomb above
    it: the row is smooth, needs no bounds, and differs from Coulomb by O(delta^2 / v^2)
    wherever the wall slips at v >> delta. ``HeapFlowProblem`` sets delta = 100 local_eps^2
    (:data:`WALL_CREEP_FACTOR`).
    """
    nodes = wall_nodes(p)
    v = p.v[nodes]
    mu, dmu = law.coefficient(v)
    scale = (law.mu_w if not law.rate_dependent else mu) * p.P_node[nodes] * p.grid.dz
    root = np.sqrt(v * v + delta * delta)
    p.add_nodal(V, nodes, scale * v / root)
    if coo is not None:
        rows = 2 * nodes + V
        coo.add(rows, rows, scale * delta * delta / root**3)
        if law.rate_dependent:
            coo.add(rows, rows, dmu * p.P_node[nodes] * p.grid.dz * v / root)


def unused_friction(law: FrictionLaw, v: np.ndarray, R_wall: np.ndarray, P: np.ndarray,
                    dz: float, delta: float = 0.0) -> np.ndarray:
    """mu_w P - tau_w at the nodes of one side wall, what its wall_state reports: from the
    discrete balance, R_v / dz, for the exact law; mu_w P (1 - v / sqrt(v^2 + delta^2)) for
    the smoothed one of :func:`regularised_coulomb` (``delta`` > 0)."""
    if delta > 0:
        return law.coefficient(v)[0] * P * (1.0 - v / np.sqrt(v**2 + delta**2))
    return R_wall / dz


def smoothing_delta(effects) -> float:
    """The slip velocity below which the wall law is viscous (:func:`regularised_coulomb`):
    WALL_CREEP_FACTOR local_eps^2 on friction walls with the regularised local law, whose
    rigid zones make the exact complementarity degenerate; 0 (the exact law) otherwise."""
    smooth = kind_of(effects.walls).stick_slip and effects.rheology == "local" \
        and effects.local_eps > 0
    return WALL_CREEP_FACTOR * float(effects.local_eps) ** 2 if smooth else 0.0


def exact_complementarity(effects, delta: float) -> bool:
    """Whether the wall carries the exact stick/slip complementarity (friction walls with the
    unsmoothed law, ``delta`` = 0)."""
    return kind_of(effects.walls).stick_slip and delta == 0.0


def wall_terms(effects, delta: float, semismooth: bool) -> tuple[list, list]:
    """The residual terms of the scene's walls (``effects.walls``, ``wall_laws``): (tractions,
    added with the bulk's terms; row replacements, applied after every other term).

    Friction: the Coulomb traction (:func:`coulomb_traction`, or :func:`regularised_coulomb`
    with ``delta`` > 0) and, on the semismooth path, the rows min(c ell, R)
    (:func:`semismooth_complementarity`); no slip: the rows v_wall = 0 (:func:`no_slip`);
    frictionless: none (the natural condition)."""
    kind = kind_of(effects.walls)
    traction, replacements = [], []
    if kind.stick_slip:
        law = law_of(effects)
        if delta > 0:
            traction.append(partial(regularised_coulomb, law=law, delta=delta))
        else:
            traction.append(partial(coulomb_traction, law=law))
            if semismooth:
                replacements.append(semismooth_complementarity)
    if kind.pins_velocity:
        replacements.append(no_slip)
    return traction, replacements


def no_slip(p: Patch, coo: JacobianCOO | None = None):
    """Replace the wall velocity rows by ``(P dz/dx) ell = 0`` (scaled like their neighbours)."""
    nodes = wall_nodes(p)
    rows = 2 * nodes + V
    scale = np.maximum(p.P_node[nodes], pressure(p.phi, p.theta, p.grid.dz)) * p.grid.dz / p.grid.dx
    p.R[rows] = scale * p.ell[nodes]
    p.R_abs[rows] = np.abs(p.R[rows])
    if coo is not None:
        coo.drop_rows(rows)
        add_ell_row(p, coo, rows, nodes, scale)


def semismooth_complementarity(p: Patch, coo: JacobianCOO | None = None):
    """Write the friction complementarity into the wall rows: ``min(c ell, R) = 0``.

    Replaces each wall v row R (the full half-cell balance with the sliding traction) by
    ``min(c ell, R)`` with the constant scale c = P dz / dx and ell = v / g. Its zeros are
    exactly v >= 0, R >= 0, v R = 0; Newton uses the generalised derivative of min (the row of
    the smaller argument). The system keeps its size and structure (plain ``newtonls``).
    """
    nodes = wall_nodes(p)
    rows = 2 * nodes + V
    c = np.maximum(p.P_node[nodes], pressure(p.phi, p.theta, p.grid.dz)) * p.grid.dz / p.grid.dx
    cl = c * p.ell[nodes]
    stick = cl < p.R[rows]
    p.R[rows] = np.where(stick, cl, p.R[rows])
    if coo is not None:
        coo.drop_rows(rows, drop=stick)
        add_ell_row(p, coo, rows, nodes, np.where(stick, c, 0.0))


def lower_bounds(grid) -> tuple[PETSc.Vec, PETSc.Vec]:
    """SNESVI bounds: v >= 0 on wall nodes, everything else free (exact +-PETSc.INFINITY)."""
    da = grid.da
    lo = da.createGlobalVec()
    hi = da.createGlobalVec()
    lo.set(PETSc.NINFINITY)
    hi.set(PETSc.INFINITY)
    (xs, ys), (xm, ym) = da.getCorners()
    a = lo.getArray().reshape(ym, xm, 2)
    a[:, grid.is_wall(xs + np.arange(xm)), V] = 0.0
    return lo, hi
