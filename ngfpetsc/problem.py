"""The discrete problem a scene asks for: the list of terms, and the SNES callbacks.

``HeapFlowProblem.terms`` holds exactly the terms the scene switches on, in order:

=====================  ===========================================  ==============================
term                   equation                                     switched on by
=====================  ===========================================  ==============================
gravity_load           momentum source phi sin(theta)               always
shear_flux             div((P/g) grad v)                            always
floor_no_slip          v = 0 at z = H                               always (rough floor)
nonlocal_diffusion     A^2 lap g                                    material.A > 0
local_relaxation       c(mu) g - S(mu, P)                           effects.form = "steady",
                                                                    nonlocal
local_fluidity         (mu_2 - mu) g - sqrt(P) I_0 s / (mu_s + s)   rheology = "local",
                                                                    local_eps > 0
dynamic_relaxation     k(mu) g + b mu g^2 / sqrt(P)                 effects.form = "dynamic"
fluidity_rate          t_0 dg/dt (the TS's U'; zero in a SNES solve)  effects.form = "dynamic"
coulomb_traction       mu_w P on the walls (+ SNESVI bound v >= 0)  effects.walls = "friction"
regularised_coulomb    mu_w P v / sqrt(v^2 + delta^2) on the walls  friction walls, local law
semismooth_            wall v rows replaced by min(c ell, R)        friction walls (default;
complementarity                                                     not with complementarity "vi")
manufactured_source    MMS sources                                  ``mms=`` (verification only)
pole_free_weight       every g row times (mu_2 - mu)^2              all but the local law
no_slip                v_wall = 0 (row replacement, last)           effects.walls = "no_slip"
=====================  ===========================================  ==============================
"""
from __future__ import annotations

import math

import numpy as np
from petsc4py import PETSc

from . import fluidity, momentum, parallel, wall_friction
from .assembly import (CSRPattern, JacobianCOO, Patch, PatchGeometry, insert_jacobian,
                       pattern_matrix)
from .grid import G, V, Grid, state_from_fields
from .scene import Scene
from .wall_laws import kind_of


_EVENTS = {name: PETSc.Log.Event(f"ngf{name}") for name in ("Residual", "Jacobian", "Precheck")}


G_FLOOR = 1e-250
"""Smallest fluidity at which the residual and Jacobian are evaluated: the shear flux
(P/g) grad v overflows for g below about 1e-307 (and inf * 0 = NaN). A trial point with a
smaller g at any node is outside the domain like g <= 0. (Flow-rate control at Q* = 1e-6 on
W = 19, 0.25 d started Newton from g = 1e-308 and ended in DIVERGED_FNORM_NAN.) The deepest
converged tail of the robustness matrix, W = 19, H = 300, reaches g = 1e-94
(runs/stress/results/matrix.md); extrapolating its decay, the floor lies near H = 800."""



def cell_mean_source(scene: Scene) -> bool:
    """Whether the steady source S(mu, P) takes sqrt(P) as its control-volume mean
    (``solver.source_sqrt_P = "cell_mean"``, the default) rather than at the node: the
    non-local law only. The exact local law (A = 0) keeps the nodal value: with the cell mean
    its eps continuation stalled at eps = 1e-12 (the Bagnold test)."""
    return (scene.effects.form == "steady" and scene.effects.rheology == "nonlocal"
            and scene.material.A > 0
            and scene.solver.get("source_sqrt_P", "cell_mean") == "cell_mean")


def face_stress_ratio(scene: Scene) -> bool:
    """Whether mu at a node is the mean of its faces' stress ratios
    (``solver.stress_ratio = "face"``, the default; ``assembly.PatchGeometry.stress_ratio_stencil``)
    rather than |grad v| / g with the nodal gradient: the non-local law only. The local law
    eliminates g from the node's own shear rate (``fluidity.local_fluidity_root``), which needs
    mu as a function of that node's g alone."""
    return (scene.effects.rheology == "nonlocal" and scene.material.A > 0
            and scene.solver.get("stress_ratio", "face") == "face")


def wall_traction_ratio(scene: Scene) -> bool:
    """Whether the face form's mu_x at a wall node is the wall's traction ratio where the wall
    law fixes it (``solver.wall_stress_ratio = "traction"``, the default;
    ``wall_friction.WallRatio``) rather than the stencil's one-sided difference everywhere
    (``"one_sided"``, the scheme before it). ``HeapFlowProblem`` gives manufactured problems
    the one-sided difference whatever this says: their wall traction is the law's plus a
    manufactured source."""
    return scene.solver.get("wall_stress_ratio", "traction") != "one_sided"


def wall_half_cell_centroid(scene: Scene) -> bool:
    """Whether each wall node's half cell evaluates the law at its centroid x = dx/4
    (``solver.wall_stress_ratio = "traction_centroid"``; ``assembly.WallHalfCell``) instead
    of at the node. Measured and not the default (docs/numerics.md, "The wall's half cell")."""
    return scene.solver.get("wall_stress_ratio", "traction") == "traction_centroid"


def stepping_stone_changes(scene: Scene) -> dict:
    """The scene keys that give the coarser stages (and a nodal stage on the scene's grid)
    the nodal scheme where the scene's own equations are the second-order one
    (``cell_mean_source``, ``face_stress_ratio``): from the column guess the second-order
    equations are much harder to reach, from an interpolated nodal solution or the nodal
    solution on the same grid they take a few Newton steps (docs/numerics.md, "How the
    second-order equations are reached"). Empty when the scene has no second-order scheme."""
    changes = {}
    if cell_mean_source(scene):
        changes["solver.source_sqrt_P"] = "node"
    if face_stress_ratio(scene):
        changes["solver.stress_ratio"] = "node"
    return changes


def term_name(term) -> str:
    """A term's name in the module docstring's table (the function's, through a partial)."""
    return getattr(term, "func", term).__name__


TERM_NAMES = ("gravity_load", "shear_flux", "floor_no_slip", "nonlocal_diffusion",
              "local_relaxation", "local_fluidity", "dynamic_relaxation", "fluidity_rate",
              "coulomb_traction", "regularised_coulomb", "semismooth_complementarity",
              "manufactured_source", "pole_free_weight", "no_slip")
"""The names of the table above (what ``replace_terms`` may name)."""


def _replaced(terms: list, replacements: dict) -> list:
    """``terms`` with each one named in ``replacements`` swapped for its replacement. A name
    of the table that this problem does not use is skipped (the SNESVI fallback's problem has
    no semismooth rows); a name outside the table is an error."""
    unknown = set(replacements) - set(TERM_NAMES)
    if unknown:
        raise ValueError(f"replace_terms: no term is called {', '.join(sorted(unknown))} "
                         f"(the terms: {', '.join(TERM_NAMES)})")
    return [replacements.get(term_name(t), t) for t in terms]


class HeapFlowProblem:
    """Residual, Jacobian, bounds and domain checks for one scene on one grid."""

    def __init__(self, scene: Scene, grid: Grid, mms=None, eliminate_g: bool = True,
                 wall_treatment: str = "semismooth", iterates: str | None = None,
                 replace_terms: dict | None = None):
        """The equations are the scene's; how they are solved is given, not read from it
        (``ngfpetsc.strategy.Strategy.problem`` passes the configuration's):

        * ``eliminate_g``: the local law's g put on its row's root after every step
          (:meth:`eliminate_fluidity`);
        * ``wall_treatment``: how the friction walls' complementarity is solved, "semismooth"
          (the rows min(c ell, R)) or "vi" (SNESVI with the bound v_wall >= 0; the strategy's
          SNESVI fallback);
        * ``iterates``: what the pre-check demands of a trial point (:meth:`step_ok`),
          "physical" (g > 0, mu < mu_2) or "extended" (g > 0); None: the wall kind's
          (``wall_laws.WallKind.iterates``);
        * ``replace_terms``: {term name: term} put in place of the scene's term of that name
          (:data:`TERM_NAMES`, the module docstring's table; a study's experiment with one
          term changed, ``runs/accuracy/order_study``); a name outside the table is an error,
          one this problem does not use is skipped. Steady solves only: the dynamic form's
          time integration builds its own problem.
        """
        self.scene, self.grid = scene, grid
        m, eff = scene.material, scene.effects
        self.material = m
        self.theta = scene.theta
        terms = [momentum.gravity_load, momentum.shear_flux, momentum.floor_no_slip]
        self.dynamic = eff.form == "dynamic"
        # the g rows of the scene's law (fluidity.fluidity_terms): its terms with the bulk's,
        # its row weight after every other term but the row replacements
        law, weights = fluidity.fluidity_terms(eff, m, cell_mean=cell_mean_source(scene))
        terms += law
        if wall_treatment not in ("semismooth", "vi"):
            raise ValueError(f"wall_treatment: {wall_treatment!r} is not 'semismooth' or 'vi'")
        # TS's implicit steps run plain newtonls (no bounds)
        semismooth = wall_treatment == "semismooth" or self.dynamic
        # the wall's terms, by its kind (wall_laws, wall_friction.wall_terms): tractions with
        # the bulk's terms, row replacements (v_wall = 0, min(c ell, R)) last
        self.wall_slip_delta = wall_friction.smoothing_delta(eff)
        traction, replacements = wall_friction.wall_terms(eff, self.wall_slip_delta, semismooth)
        terms += traction
        if mms is not None:
            from .mms import manufactured_source
            terms.append(manufactured_source(mms))
        self.terms = _replaced(terms + weights + replacements, replace_terms or {})
        exact_wall = wall_friction.exact_complementarity(eff, self.wall_slip_delta)
        self.uses_vi = exact_wall and not semismooth
        self.complementarity = exact_wall
        iterates = iterates or kind_of(eff.walls).iterates
        if iterates not in ("physical", "extended"):
            raise ValueError(f"iterates: {iterates!r} is not 'physical' or 'extended'")
        self.keep_physical = iterates == "physical"
        self.eliminate_g = (eff.rheology == "local" and eff.local_eps > 0 and not self.dynamic
                            and mms is None and eliminate_g)
        self._patterns = {}         # CSR structure of the Jacobian's triplets, by kind
        self._local = grid.da.createLocalVec()
        self._geometry = PatchGeometry(
            grid, m.phi, self.theta,
            face_stress_ratio=face_stress_ratio(scene),
            wall_ratio=(wall_friction.wall_ratio(eff, self.wall_slip_delta, m.mu_2)
                        if wall_traction_ratio(scene) and mms is None else None),
            half_cell_centroid=wall_half_cell_centroid(scene))
        self._last_patch = None     # the last evaluated patch (``evaluate``)
        self._assembled_at = None   # (patch, triplets, structure) of pattern_matrix's assembly

    def pattern_matrix(self, X: PETSc.Vec) -> PETSc.Mat:
        """A matrix with exactly the nonzeros of this problem's Jacobian (assembled once at
        X for its structure, ``assembly.pattern_matrix``): the matrix of direct solves and of
        Newton phases (``newton._make_snes``). The assembly that finds the structure is kept
        for the run's first Jacobian, which SNES asks for at the same X."""
        pattern = self._patterns.get(False)
        if pattern is None:
            self._assembled_at = self.jacobian_triplets(X)
            pattern = self._assembled_at[2]
        return pattern_matrix(pattern, self._geometry)

    def jacobian_triplets(self, X: PETSc.Vec, Xdot: PETSc.Vec | None = None,
                          shift: float = 0.0) -> tuple[Patch, JacobianCOO, CSRPattern]:
        """(patch, triplets, their CSR structure) of the Jacobian at X (and U' = ``Xdot``).

        The first assembly of each kind (steady, or a TS step's with U') collects the
        triplets and builds their structure; later ones refill it (``JacobianCOO``). A list
        that does not fit it (a term whose structure changed) makes the evaluation run again
        collecting, with a new structure, on every rank if on one (collective)."""
        kind = Xdot is not None
        pattern = self._patterns.get(kind)
        kept, self._assembled_at = self._assembled_at, None
        if kept is not None and not kind and kept[2] is pattern \
                and np.array_equal(kept[0].state, self.patch(X).state):
            return kept         # the assembly pattern_matrix made at this state
        p, coo = self.evaluate(X, jacobian=True, Xdot=Xdot, shift=shift, structure=pattern)
        # every rank rebuilds if one must: the evaluation again is collective (its scatter)
        if pattern is None or not parallel.on_all(self.grid.da.getComm(), coo.fits):
            if pattern is not None:
                del coo
                self._patterns.pop(kind)
                p, coo = self.evaluate(X, jacobian=True, Xdot=Xdot, shift=shift)
            pattern = self._patterns[kind] = CSRPattern(coo, p.geometry)
            coo.adopt(pattern)
        return p, coo, pattern

    def release_assembly(self) -> None:
        """Drop what only speeds up later assemblies (the Jacobian's CSR structures, the last
        patch): for a solved stage whose problem is kept for its record while the next stage
        assembles on a finer grid. A later assembly rebuilds them."""
        self._patterns = {}
        self._last_patch = None
        self._assembled_at = None

    # --- evaluation ------------------------------------------------------------------------
    def patch(self, X: PETSc.Vec, Xdot: PETSc.Vec | None = None, shift: float = 0.0) -> Patch:
        """The ghosted patch of X; with ``Xdot`` (a TS's U') and ``shift`` (its dU'/dU) the
        patch also carries the time derivative of ln g (``Patch.lng_dot``)."""
        self.grid.da.globalToLocal(X, self._local)
        p = Patch(self._geometry, self._local.getArray(readonly=True).copy())
        if Xdot is not None:
            self.grid.da.globalToLocal(Xdot, self._local)
            p.lng_dot = self._local.getArray(readonly=True).reshape(-1, 2)[:, G].copy()
            p.shift = shift
        return p

    def evaluate(self, X: PETSc.Vec, jacobian: bool = False, Xdot: PETSc.Vec | None = None,
                 shift: float = 0.0, structure: CSRPattern | None = None):
        """Run every term on the patch of X (and U' = ``Xdot``, see :meth:`patch`); returns
        (patch, coo or None). ``structure``: the CSR structure the Jacobian's triplets refill
        (:meth:`jacobian_triplets`).

        A residual-only evaluation at the state of the previous evaluation returns that
        patch again (the SNES residual, the convergence test and the line search's merit
        all ask for the same iterate): the patches are read, never changed, after the terms.
        """
        p = self.patch(X, Xdot, shift)
        last = self._last_patch
        if (not jacobian and Xdot is None and last is not None
                and np.array_equal(last.state, p.state)):
            return last, None
        coo = p.new_jacobian(structure) if jacobian else None
        for term in self.terms:
            term(p, coo=coo)
        self._last_patch = p if Xdot is None else None
        return p, coo

    def in_domain(self, p: Patch) -> bool:
        """Local check that the residual is defined in floating point: G_FLOOR <= g < inf on
        owned nodes, v finite.

        (mu < mu_2 is not needed during the iteration: see ``fluidity.pole_free_weight``.)
        """
        g = p.g[p.own]
        return bool(np.all(g >= G_FLOOR) and np.all(np.isfinite(g))
                    and np.all(np.isfinite(p.v[p.own])))

    def step_ok(self, p: Patch) -> bool:
        """What the pre-check demands of a trial point (``solver.iterates``)."""
        return self.physical(p) if self.keep_physical else self.in_domain(p)

    def physical(self, p: Patch) -> bool:
        """The physical bounds of a solution: g > 0, mu < mu_2 wherever the g rows evaluate
        the law (``Patch.law_point``: the nodes, the wall half cells' centroids in their
        place; v >= 0 is checked on output)."""
        return self.in_domain(p) and bool(np.all(p.law_point[0] < self.material.mu_2))

    # --- SNES callbacks --------------------------------------------------------------------
    def residual(self, snes, X, F, Xdot=None):
        with _EVENTS["Residual"]:
            p, _ = self.evaluate(X, Xdot=Xdot)
            out = F.getArray().reshape(p.ym, p.xm, 2)
            if self.in_domain(p):
                out[...] = p.owned_rows(p.R)
            else:
                out[...] = np.nan   # outside the physical domain: the line search must back off

    def jacobian(self, snes, X, J, P, Xdot=None, shift: float = 0.0):
        with _EVENTS["Jacobian"]:
            p, coo, pattern = self.jacobian_triplets(X, Xdot, shift)
            insert_jacobian(P, coo, p, pattern)
            if J.handle != P.handle:
                J.assemble()

    # --- TS callbacks (the dynamic form: F(t, U, U') = 0) -----------------------------------
    def ifunction(self, ts, t, U, Udot, F):
        self.residual(None, U, F, Xdot=Udot)

    def ijacobian(self, ts, t, U, Udot, shift, J, P):
        self.jacobian(None, U, J, P, Xdot=Udot, shift=shift)
        return True

    def merit_rows(self, p: Patch) -> np.ndarray:
        """Owned residual rows (ym, xm, 2) with satisfied complementarity removed: a wall row
        whose node sits on the bound (ell <= 0) counts only if it pulls inwards (R < 0)."""
        R = p.owned_rows(p.R).copy()
        if self.complementarity:
            i = p.xs + np.arange(p.xm)
            wall = self.grid.is_wall(i)
            Rv = R[..., 0]
            at_bound = wall[None, :] & (p.ell[p.own].reshape(p.ym, p.xm) <= 0)
            Rv[at_bound] = np.minimum(Rv[at_bound], 0.0)
        return R

    def eliminate_fluidity(self, T: PETSc.Vec):
        """Local rheology: put every g on the root of its own row for the v of T (v kept).

        The local law's g row at a node involves only that node's g and its shear rate, and it
        has exactly one root (``fluidity.local_fluidity_root``). Solving it after each step
        eliminates g: the Newton iteration becomes Newton on the velocity alone, never at a
        state with g far from the law (a tiny g where mu > mu_s, say) that the coupled
        linearisation describes badly.
        """
        p = self.patch(T)
        a = T.getArray().reshape(p.ym, p.xm, 2)
        own = p.own
        v = p.v[own]
        if not np.all(np.isfinite(v)):
            return
        g = fluidity.local_fluidity_root(p.gradient.s, p.P_node[own], self.material,
                                         float(self.scene.effects.local_eps))
        ell, lng = state_from_fields(v, g)
        a[..., V], a[..., G] = ell.reshape(p.ym, p.xm), lng.reshape(p.ym, p.xm)

    def continue_local_eps(self, X: PETSc.Vec, eps_old: float):
        """Local rheology: turn the solution X at ``eps_old`` into the start at this problem's
        eps, at fixed stress: every ln g shifted by ln(g(mu, eps) / g(mu, eps_old)) at its
        node's mu (``fluidity.local_fluidity_eps_ratio``), ell kept, then g eliminated.

        At fixed ell the creeping v scales with g, so mu = |grad v| / g and the stress keep
        their values and the momentum rows stay balanced: the start differs from the solution
        only where the yield surface moves. Started from X itself (v kept), the elimination
        moves mu instead, every static node's stress changes and the merit search cuts the
        first Newton steps to 0.1 (W = 19, H = 20, 0.125 d, 26.1 deg: 50, 44 and 59 Newton
        iterations for eps = 5e-3, 2.5e-3 and 1.25e-3, 26, 15 and 15 from this start).
        """
        p = self.patch(X)
        ratio = fluidity.local_fluidity_eps_ratio(p.mu, self.material, eps_old,
                                                  float(self.scene.effects.local_eps))
        a = X.getArray().reshape(p.ym, p.xm, 2)
        a[..., G] += np.log(ratio).reshape(p.ym, p.xm)
        if self.eliminate_g:
            self.eliminate_fluidity(X)

    # --- diagnostics -----------------------------------------------------------------------
    def row_errors(self, p: Patch) -> np.ndarray:
        """|F_i| / (sum of |terms| of row i) on the owned rows (ym, xm, 2), VI-aware."""
        return np.abs(self.merit_rows(p)) / np.maximum(p.owned_rows(p.R_abs), np.finfo(float).tiny)

    def pointwise_error(self, X: PETSc.Vec) -> float:
        """max_i |F_i| / (sum of |terms| of row i) over all ranks; VI-aware on friction walls.

        A wall row with v = 0 (sticking, at its bound) only violates if F_i < 0.
        """
        return self.residual_measures(X)[0]

    def residual_measures(self, X: PETSc.Vec) -> tuple[float, float]:
        """(the pointwise error, inf outside the physical bounds; the 2-norm of the row-scaled
        residual ||D F||, the norm pseudo-transient continuation steers by), all ranks."""
        p, _ = self.evaluate(X)
        err = self.row_errors(p)
        comm = X.getComm().tompi4py()
        scaled_norm = math.sqrt(parallel.total(comm, float(np.sum(err**2))))
        if not self.physical(p):   # never converged outside the physical bounds
            err = np.full_like(err, np.inf)
        local = float(err.max()) if err.size else 0.0
        return parallel.largest(comm, local), scaled_norm

    def worst_row(self, X: PETSc.Vec) -> dict:
        """Where the pointwise error of X is largest (all ranks): field, x, z, error, mu/mu_2, g.

        Rows outside the physical domain (g not finite, mu >= mu_2) count as error inf."""
        p, _ = self.evaluate(X)
        with np.errstate(invalid="ignore", divide="ignore"):
            err = self.row_errors(p)
            mu_ratio = (p.mu / self.material.mu_2).reshape(p.ym, p.xm)
        g = p.g[p.own].reshape(p.ym, p.xm)
        bad = ~np.isfinite(g) | ~(g > 0) | ~(mu_ratio < 1.0)
        err = np.where(np.isfinite(err), err, np.inf)
        err[bad] = np.inf
        best = None
        if err.size:
            j, i, k = np.unravel_index(int(np.argmax(err)), err.shape)
            best = {"error": float(err[j, i, k]), "field": "vg"[k],
                    "x": float(self.grid.x[p.xs + i]), "z": float(self.grid.z[p.ys + j]),
                    "mu_over_mu2": float(mu_ratio[j, i]), "g": float(g[j, i])}
        rows = [r for r in X.getComm().tompi4py().allgather(best) if r is not None]
        return max(rows, key=lambda r: r["error"]) if rows else {}

    def snap_to_bound(self, X: PETSc.Vec) -> int:
        """Set to exactly 0 the wall velocities that sit on the bound up to round-off.

        SNESVI (RSLS) calls a bounded unknown active when it is within 1e-8 of its bound and
        its residual is positive, and then never moves it again; the semismooth rows
        min(v, F) = 0 leave v = +-(linear solver's error) on a sticking wall. Both are put on
        the bound (and negative ones always). Returns how many were set (all ranks).
        """
        p, _ = self.evaluate(X)
        i = p.i[p.own]
        wall = self.grid.is_wall(i)
        ell = p.ell[p.own]
        R = p.R[2 * p.own]
        snap = wall & (wall_friction.held_active(ell, R) | (ell < 0))
        a = X.getArray().reshape(-1, 2)
        a[snap, 0] = 0.0
        return parallel.total(X.getComm(), int(snap.sum()))

    def fields(self, X: PETSc.Vec) -> PETSc.Vec:
        """A global vector of derived fields per node: [mu, R_v] (R_v: the v-row residual)."""
        p, _ = self.evaluate(X)
        D = self.grid.da.createGlobalVec()
        out = D.getArray().reshape(p.ym, p.xm, 2)
        out[..., 0] = p.mu.reshape(p.ym, p.xm)
        out[..., 1] = p.owned_rows(p.R)[..., 0]
        return D

    def bounds(self):
        return wall_friction.lower_bounds(self.grid)


__all__ = ["HeapFlowProblem", "G", "cell_mean_source", "face_stress_ratio", "wall_traction_ratio",
           "wall_half_cell_centroid",
           "stepping_stone_changes"]
