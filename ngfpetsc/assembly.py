"""Vectorised finite-volume assembly on one rank's ghosted DMDA patch.

A :class:`Patch` holds the state (v, g) on the ghosted local patch (its grid part, the same at
every evaluation, is a :class:`PatchGeometry`), flattened in DMDA order
(node n = lj * gnx + li, unknown 2 n + field). Physics terms (``momentum``, ``fluidity``,
``wall_friction``, ``mms``) add to

* ``R`` - residual rows (2 per node, integrated over the control volume),
* ``R_abs`` - the sum of |individual contributions| per row: the size against which the row is
  judged converged (``HeapFlowProblem.pointwise_error``),
* a :class:`JacobianCOO` - (row, col, value) triplets in local numbering,

using two building blocks: two-point face fluxes (:attr:`PatchGeometry.faces`) and nodal terms
on owned nodes with a gradient stencil (:attr:`Patch.gradient`). No Python loop runs over grid
points.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from petsc4py import PETSc

from .grid import G, V, Grid, fields_from_state, dv_dstate
from .rheology import pressure, pressure_gradient


@dataclass
class Faces:
    """Faces between node a and node b (flat local node indices), with geometry.

    ``ratio`` = face length / node distance; ``P`` = pressure on the face.
    """

    a: np.ndarray
    b: np.ndarray
    ratio: np.ndarray
    P: np.ndarray


@dataclass
class RatioTerms:
    """One component of the nodal stress ratio on owned nodes, two terms k per node::

        mu_c = sum_k w_k (m_k v[b_k] - v[a_k]) / gbar_k,    gbar_k = (g[c0_k] + g[c1_k]) / 2

    Each array is (2, n_owned); m is 1, or 0 for the floor's v(H) = 0."""

    a: np.ndarray
    b: np.ndarray
    w: np.ndarray
    m: np.ndarray
    c0: np.ndarray
    c1: np.ndarray

    def gbar(self, g: np.ndarray) -> np.ndarray:
        return 0.5 * (g[self.c0] + g[self.c1])

    def dv(self, v: np.ndarray) -> np.ndarray:
        return self.m * v[self.b] - v[self.a]

    def value(self, v: np.ndarray, g: np.ndarray) -> np.ndarray:
        return np.sum(self.w * (self.dv(v) / self.gbar(g)), axis=0)


@dataclass
class StressRatio:
    """mu = |(mu_x, mu_z)| on owned nodes from the face stresses of the momentum flux
    (:attr:`PatchGeometry.stress_ratio_stencil`)."""

    mux: np.ndarray
    muz: np.ndarray
    x: RatioTerms
    z: RatioTerms

    @cached_property
    def mu(self) -> np.ndarray:
        return np.hypot(self.mux, self.muz)


@dataclass
class Gradient:
    """Nodal gradient of v on owned nodes: ``vx = sum_k wx[k] v[nbx[k]]`` (same for z)."""

    vx: np.ndarray
    vz: np.ndarray
    nbx: np.ndarray  # (3, n_owned) neighbour node indices
    wx: np.ndarray   # (3, n_owned) weights
    nbz: np.ndarray
    wz: np.ndarray

    @cached_property
    def s(self) -> np.ndarray:
        """|grad v| (the equivalent shear rate gdot)."""
        return np.hypot(self.vx, self.vz)


class JacobianCOO:
    """Collects Jacobian triplets (row, col, value) in local (ghosted) numbering.

    Terms add entries in the physical columns (d/dv, d/dg); :meth:`CSRPattern.values` sums them
    into CSR order and applies the chain rule to the stored unknowns. Rows of ghost nodes are
    collected too and dropped there (so a term need not filter them).
    """

    def __init__(self, owned_node: np.ndarray):
        self.owned_node = owned_node
        self.rows, self.cols, self.vals = [], [], []
        self._row_ops = []     # (number of lists collected before, factor per row)

    def add(self, rows, cols, vals):
        rows, cols, vals = np.broadcast_arrays(rows, cols, vals)
        # local indices fit 32 bits; the triplets are the assembly's largest arrays
        self.rows.append(rows.ravel().astype(np.int32))
        self.cols.append(cols.ravel().astype(np.int32))
        self.vals.append(vals.ravel())

    def drop_rows(self, rows, drop=None):
        """Zero every entry collected so far in ``rows`` (where ``drop``, default all of them),
        for rows replaced by a constraint. The entries stay, as zeros, so that the triplets of
        every assembly are the same list (:class:`CSRPattern`)."""
        self.scale_rows(rows, 0.0 if drop is None else np.where(drop, 0.0, 1.0))

    def scale_rows(self, rows, factor):
        """Multiply every entry collected so far in ``rows`` by ``factor`` (same order)."""
        f = np.ones(2 * self.owned_node.size)
        f[rows] = factor
        self._row_ops.append((len(self.vals), f))

    def row_scaled_values(self) -> list[np.ndarray]:
        """The values of each added list with the row operations that followed it applied
        (each list multiplied once, by the product of those operations)."""
        out = list(self.vals)
        ops = self._row_ops
        suffix = None
        for m in range(len(ops) - 1, -1, -1):
            end, f = ops[m]
            suffix = f if suffix is None else suffix * f
            for k in range(ops[m - 1][0] if m > 0 else 0, end):
                out[k] = out[k] * suffix[self.rows[k]]
        return out


class CSRPattern:
    """The CSR structure of one list of triplets, kept to refill values.

    Every assembly on a given problem collects the same triplets in the same order (terms
    zero what they replace instead of removing it), so sorting them into CSR order, the
    costly part, is done once: later assemblies only sum the values into place
    (``np.bincount``). The structure also holds the (row, ln g column) entry next to every v
    column entry, where the chain rule of :meth:`values` puts its second part.
    """

    REACH = 2
    """Stencil reach in nodes (the one-sided gradient's second neighbour): a row's columns
    lie in the (2 REACH + 1)^2 box of nodes around it, both fields."""

    def __init__(self, coo: JacobianCOO, geometry: "PatchGeometry"):
        assert (V, G) == (0, 1)             # the ln g column of a node is its v column + 1
        self.sizes = [r.size for r in coo.rows]
        rows = np.concatenate(coo.rows) if coo.rows else np.zeros(0, dtype=np.int32)
        cols = np.concatenate(coo.cols) if coo.cols else np.zeros(0, dtype=np.int32)
        self.rows, self.cols = rows, cols
        n_local = 2 * geometry.n_nodes
        keep = coo.owned_node[rows >> 1]
        rk, ck = rows[keep], cols[keep]
        # Each entry as (row, slot of its column in the row's stencil box): in a row, the
        # slots sort like the columns, and the distinct entries are the set slots of a
        # boolean table, found without sorting the triplets (np.unique of row * n + col took
        # 1.9 s of each new problem's first assembly on W = 142, H = 140, 0.25 d). A patch
        # too narrow for the box, or an entry outside it, takes the sort.
        R, gnx = self.REACH, geometry.gnx
        width = 2 * R + 1
        di = geometry.i[ck >> 1] - geometry.i[rk >> 1]
        dj = geometry.j[ck >> 1] - geometry.j[rk >> 1]
        field_c = ck & 1
        boxed = gnx > 2 * R and not (np.any(np.abs(di) > R) or np.any(np.abs(dj) > R))
        slots = 2 * width * width if boxed else n_local
        key = rk.astype(np.int64) * slots + \
            ((2 * ((dj + R) * width + di + R) + field_c) if boxed else ck)
        del di, dj, rk, ck
        chained = key[field_c == V] + 1               # the chain rule's ln g entries
        if boxed:
            table = np.zeros(n_local * slots, dtype=bool)
            table[key] = True
            table[chained] = True
            uniq = np.flatnonzero(table)
            del table
            rank = np.empty(n_local * slots, dtype=np.int32)   # entry number of a set slot
            rank[uniq] = np.arange(uniq.size, dtype=np.int32)
            number = rank.__getitem__
        else:
            uniq = np.unique(np.concatenate([key, chained]))
            number = lambda k: np.searchsorted(uniq, k)   # noqa: E731
        self.nnz = uniq.size
        self.position = np.full(rows.size, self.nnz, dtype=np.int32)   # ghost rows: a sink
        self.position[keep] = number(key)
        del key, chained
        row, slot = np.divmod(uniq, slots)
        counts = np.bincount(row, minlength=n_local)
        self.indptr = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
        if boxed:
            box, field = np.divmod(slot, 2)
            box_j, box_i = np.divmod(box, width)
            cols_u = 2 * ((row >> 1) + box_i - R + (box_j - R) * gnx) + field
        else:
            cols_u, field = slot, slot & 1
        self.indices = cols_u.astype(PETSc.IntType)
        self._v_entry = np.flatnonzero(field == V)
        self._lng_entry = number(uniq[self._v_entry] + 1)
        self._v_node = self.indices[self._v_entry] // 2

    def matches(self, coo: JacobianCOO) -> bool:
        """Whether ``coo`` holds the triplets this structure was built from."""
        if [r.size for r in coo.rows] != self.sizes:
            return False
        start = 0
        for r, c in zip(coo.rows, coo.cols):
            end = start + r.size
            if not (np.array_equal(r, self.rows[start:end])
                    and np.array_equal(c, self.cols[start:end])):
                return False
            start = end
        return True

    def values(self, coo: JacobianCOO, ell: np.ndarray, g: np.ndarray) -> np.ndarray:
        """CSR values in the columns of the stored unknowns (ell, ln g) at every local node.

        Terms give d/dv and d/dg; with v = ell h(g) and g = exp(ln g)
        (``grid.fields_from_state``)::

            dR/d ell = h(g) dR/dv,     dR/d ln g = ell g h'(g) dR/dv + g dR/dg

        so each v column entry also feeds the ln g column of the same node.
        """
        vals = coo.row_scaled_values()
        physical = np.bincount(self.position, np.concatenate(vals) if vals else np.zeros(0),
                               minlength=self.nnz + 1)[:self.nnz]
        dv_dell, dv_du = dv_dstate(ell, g)
        column_factor = np.empty(2 * ell.size)
        column_factor[V::2], column_factor[G::2] = dv_dell, g
        out = physical * column_factor[self.indices]
        out[self._lng_entry] += physical[self._v_entry] * dv_du[self._v_node]
        return out


class PatchGeometry:
    """What the grid fixes on one rank's ghosted patch, whatever the state: node indices, owned
    nodes, faces, gradient stencils and pressures. Built once per problem (``HeapFlowProblem``)
    and shared by the :class:`Patch` of every evaluation."""

    def __init__(self, grid: Grid, phi: float, theta: float, face_stress_ratio: bool = True):
        """``face_stress_ratio``: mu at a node from the mean of its faces' stress ratios
        (:attr:`stress_ratio_stencil`, the default); else |grad v| / g with the nodal
        gradient (:attr:`gradient_stencil`, scene key ``solver.stress_ratio``)."""
        da = grid.da
        self.face_stress_ratio = face_stress_ratio
        (self.gxs, self.gys), (self.gnx, self.gny) = da.getGhostCorners()
        (self.xs, self.ys), (self.xm, self.ym) = da.getCorners()
        self.grid = grid
        self.phi, self.theta = phi, theta
        self.n_nodes = self.gny * self.gnx
        gi = self.gxs + np.arange(self.gnx)
        gj = self.gys + np.arange(self.gny)
        self.i = np.tile(gi, self.gny)           # global column index of each local node
        self.j = np.repeat(gj, self.gnx)         # global row (depth) index of each local node
        self.owned_node = ((self.i >= self.xs) & (self.i < self.xs + self.xm)
                           & (self.j >= self.ys) & (self.j < self.ys + self.ym))
        self.own = np.flatnonzero(self.owned_node)  # owned nodes, in DMDA order

    # --- geometry -------------------------------------------------------------------------
    @cached_property
    def P_node(self) -> np.ndarray:
        """Hydrostatic pressure P = phi cos(theta) z at every local node."""
        return pressure(self.phi, self.theta, self.grid.z[self.j])

    @cached_property
    def P_cell_mean_root(self) -> np.ndarray:
        """The pressure whose root is the control-volume mean of sqrt(P) at every local node:
        ``phi cos(theta) ((2/3) ((z + dz/2)^(3/2) - (z - dz/2)^(3/2)) / dz)^2``.

        Exact for the sqrt(P) of the non-local law's source S(mu, P). The nodal sqrt(P(z)) is
        3 / (2 sqrt 2) = 1.06 times the top cell's mean at every spacing, which adds
        0.0218 h^(3/2) to Q* of the W = 19, 28 deg scene (runs/accuracy/order_study.py).
        """
        gr = self.grid
        z = gr.z[self.j]
        top, bottom = np.maximum(z - 0.5 * gr.dz, 0.0) ** 1.5, (z + 0.5 * gr.dz) ** 1.5
        return pressure_gradient(self.phi, self.theta) * ((2.0 / 3.0) * (bottom - top) / gr.dz) ** 2

    @cached_property
    def inv_sqrt_P_cv(self) -> np.ndarray:
        """Control-volume average of P^(-1/2) at every local node (the cell [z - dz/2, z + dz/2]).

        ``(2 / (dz sqrt(phi cos theta))) (sqrt(z + dz/2) - sqrt(z - dz/2))``: exact for the
        singular weight of the dynamic form's b mu g^2 / sqrt(P). The midpoint value
        1 / sqrt(P(z)) would integrate z^(-1/2) over the top cell with a relative error of
        1 - 1/sqrt(2) at every spacing, an O(dz^(1/2)) error in g at the free surface.
        """
        gr = self.grid
        z = gr.z[self.j]
        top, bottom = np.sqrt(np.maximum(z - 0.5 * gr.dz, 0.0)), np.sqrt(z + 0.5 * gr.dz)
        return 2.0 * (bottom - top) / (gr.dz * np.sqrt(pressure_gradient(self.phi, self.theta)))

    def area(self, nodes) -> np.ndarray:
        """Control-volume area of the given nodes."""
        return self.grid.cv_width(self.i[nodes]) * self.grid.dz

    @cached_property
    def faces(self) -> Faces:
        """Every interior face whose two nodes are both on this patch (x faces, then z faces)."""
        gr, nx = self.grid, self.gnx
        n = np.arange(self.n_nodes)
        ax = n[(n % nx) < nx - 1]
        az = n[n < self.n_nodes - nx]
        pc = pressure_gradient(self.phi, self.theta)
        ratio_x = np.full(ax.size, gr.dz / gr.dx)
        ratio_z = gr.cv_width(self.i[az]) / gr.dz
        P_x = pc * gr.z[self.j[ax]]
        P_z = pc * (self.j[az] + 1) * gr.dz        # face between rows j and j + 1
        return Faces(a=np.concatenate([ax, az]), b=np.concatenate([ax + 1, az + nx]),
                     ratio=np.concatenate([ratio_x, ratio_z]), P=np.concatenate([P_x, P_z]))

    @cached_property
    def gradient_stencil(self):
        """Neighbours and weights (nbx, wx, nbz, wz) of the second-order nodal grad v on owned
        nodes (:attr:`Patch.gradient`).

        Central differences inside (v_x = 0 on the symmetry line of a mirrored grid); one-sided
        3-point differences on the walls (x) and in the top row (z, nodes at dz/2, 3dz/2,
        5dz/2); in the bottom row the floor value v(H) = 0 at distance dz/2 closes the 3-point
        formula (weights -1/3, -1, 4/3 over dz).
        """
        gr, own = self.grid, self.own
        i, j = self.i[own], self.j[own]
        dx, dz = gr.dx, gr.dz
        one = np.ones(own.size)
        # x direction: offsets (in nodes) and weights
        ox = np.stack([-one, 0 * one, one])
        wx = np.stack([-one, 0 * one, one]) / (2 * dx)
        left, right = i == 0, i == gr.nx
        ox[:, left] = np.array([[0.0], [1.0], [2.0]])
        wx[:, left] = np.array([[-3.0], [4.0], [-1.0]]) / (2 * dx)
        ox[:, right] = np.array([[0.0], [-1.0], [-2.0]])
        wx[:, right] = np.array([[3.0], [-4.0], [1.0]]) / (2 * dx)
        centre = gr.is_centre(i)           # symmetry line: v_x = 0 (v_{i+1} = v_{i-1})
        ox[:, centre] = 0.0
        wx[:, centre] = 0.0
        oz = np.stack([-one, 0 * one, one])
        wz = np.stack([-one, 0 * one, one]) / (2 * dz)
        top, bottom = j == 0, j == gr.nz - 1
        oz[:, top] = np.array([[0.0], [1.0], [2.0]])
        wz[:, top] = np.array([[-3.0], [4.0], [-1.0]]) / (2 * dz)
        oz[:, bottom] = np.array([[-1.0], [0.0], [0.0]])
        wz[:, bottom] = np.array([[-1.0 / 3.0], [-1.0], [0.0]]) / dz
        nbx = own[None, :] + ox.astype(int)
        nbz = own[None, :] + oz.astype(int) * self.gnx
        return nbx, wx, nbz, wz

    @cached_property
    def stress_ratio_stencil(self) -> tuple[RatioTerms, RatioTerms]:
        """The terms of the nodal stress ratio's x and z components (:class:`RatioTerms`,
        :attr:`Patch.stress_ratio`).

        Inside, the terms are the two faces' ratios ``(v_b - v_a) / (h gbar)``, gbar the face
        fluidity of the momentum flux: the ratio is the face stress over the face pressure, so
        in a layer of uniform tau / P every face has the same ratio and so has the node,
        whatever the profile of g. The nodal |grad v| / g_n instead weighs the two face
        fluidities against the node's: in the 1-D layer it gives
        ``tan(theta) (g_- + 2 g + g_+) / (4 g) = tan(theta) (1 + dz^2 g'' / (4 g))``, an error
        that the source's c(mu) ~ |mu - mu_s| amplifies where mu is near mu_s (docs/numerics.md).

        The top row extrapolates the ratios of the faces at dz and 2 dz to the node (1.5,
        -0.5); the bottom row interpolates the face above (at -dz/2) and the floor's half face
        (v(H) = 0, the node's g; its ratio belongs to +dz/4) to the node (1/3, 2/3, the half
        face's length dz/2 making the weight 4/(3 dz)). The wall columns keep the one-sided
        difference over the node's own g, ``(-3 v_0 + 4 v_1 - v_2) / (2 dx g_0)``: with the
        wall faces' fluidities the no-slip corner diverged. The symmetry line has mu_x = 0.
        With a uniform g every weight is that of :attr:`gradient_stencil`.
        """
        gr, own, nx = self.grid, self.own, self.gnx
        i, j = self.i[own], self.j[own]

        def terms(step, h):
            a, b = np.stack([own - step, own]), np.stack([own, own + step])
            return RatioTerms(a=a, b=b, w=np.full(a.shape, 0.5 / h), m=np.ones(a.shape),
                              c0=a.copy(), c1=b.copy())

        def put(t, where, a, b, w, c0, c1, m=(1.0, 1.0)):
            for name, rows in (("a", a), ("b", b), ("c0", c0), ("c1", c1)):
                getattr(t, name)[:, where] = np.stack(rows)[:, where]
            t.w[:, where] = np.array(w)[:, None]
            t.m[:, where] = np.array(m)[:, None]

        tx = terms(1, gr.dx)
        left, right, centre = i == 0, i == gr.nx, gr.is_centre(i)
        wall = (1.5 / gr.dx, -0.5 / gr.dx)
        put(tx, left, (own, own + 1), (own + 1, own + 2), wall, (own, own), (own, own))
        put(tx, right, (own - 1, own - 2), (own, own - 1), wall, (own, own), (own, own))
        put(tx, centre, (own, own), (own, own), (0.0, 0.0), (own, own), (own, own))
        tz = terms(nx, gr.dz)
        top, bottom = j == 0, j == gr.nz - 1
        put(tz, top, (own, own + nx), (own + nx, own + 2 * nx), (1.5 / gr.dz, -0.5 / gr.dz),
            (own, own + nx), (own + nx, own + 2 * nx))
        put(tz, bottom, (own - nx, own), (own, own), (1.0 / (3 * gr.dz), 4.0 / (3 * gr.dz)),
            (own - nx, own), (own, own), m=(1.0, 0.0))
        return tx, tz


class Patch:
    """State (v, g) of one rank's ghosted patch for one residual/Jacobian evaluation, with the
    residual rows it accumulates; the grid's part is :attr:`geometry` (its attributes are
    reachable on the patch itself: ``p.own``, ``p.faces``, ``p.P_node``, ...)."""

    def __init__(self, geometry: PatchGeometry, local_array: np.ndarray):
        self.geometry = geometry
        self.state = local_array                 # (ell, ln g) per local node, interleaved
        u = local_array.reshape(geometry.n_nodes, 2)
        self.ell = u[:, V]                       # the state holds ell = v / g and ln g
        self.v, self.g = fields_from_state(u[:, V], u[:, G])
        self.R = np.zeros(2 * geometry.n_nodes)
        self.R_abs = np.zeros(2 * geometry.n_nodes)
        self.lng_dot = None      # d(ln g)/dt at every local node, inside a TS step only
        self.shift = 0.0         # the TS's dU'/dU of that step

    def __getattr__(self, name):
        # only reached for names the patch does not hold: the geometry's
        if name == "geometry":
            raise AttributeError(name)
        return getattr(self.geometry, name)

    @cached_property
    def gradient(self) -> Gradient:
        """Second-order nodal grad v on owned nodes (``PatchGeometry.gradient_stencil``)."""
        nbx, wx, nbz, wz = self.geometry.gradient_stencil
        vx = np.sum(wx * self.v[nbx], axis=0)
        vz = np.sum(wz * self.v[nbz], axis=0)
        return Gradient(vx=vx, vz=vz, nbx=nbx, wx=wx, nbz=nbz, wz=wz)

    @cached_property
    def stress_ratio(self) -> StressRatio:
        """mu from the faces' stress ratios (``PatchGeometry.stress_ratio_stencil``)."""
        tx, tz = self.geometry.stress_ratio_stencil
        return StressRatio(mux=tx.value(self.v, self.g), muz=tz.value(self.v, self.g), x=tx, z=tz)

    @cached_property
    def mu(self) -> np.ndarray:
        """Stress ratio mu on owned nodes: :attr:`stress_ratio` (the default) or
        |grad v| / g with the nodal gradient."""
        if self.geometry.face_stress_ratio:
            return self.stress_ratio.mu
        return self.gradient.s / self.g[self.own]

    # --- accumulation helpers --------------------------------------------------------------
    def add_flux(self, field: int, faces: Faces, D: np.ndarray):
        """Face quantity D leaves node a and enters node b: R_a += D, R_b -= D."""
        n2 = 2 * self.n_nodes
        ra, rb = 2 * faces.a + field, 2 * faces.b + field
        self.R += np.bincount(ra, D, n2) - np.bincount(rb, D, n2)
        aD = np.abs(D)
        self.R_abs += np.bincount(ra, aD, n2) + np.bincount(rb, aD, n2)

    def add_nodal(self, field: int, nodes: np.ndarray, value: np.ndarray, size=None):
        """R[node] += value; ``size`` (default |value|) is what the row's scale grows by:
        pass the sum of |parts| when ``value`` combines parts that cancel."""
        rows = 2 * nodes + field          # nodes are distinct within one call
        self.R[rows] += value
        self.R_abs[rows] += np.abs(value) if size is None else size

    def owned_rows(self, arr: np.ndarray) -> np.ndarray:
        """Owned part of a per-row array, shaped (ym, xm, 2) like the global vector."""
        return arr.reshape(self.n_nodes, 2)[self.own].reshape(self.ym, self.xm, 2)

    def new_jacobian(self) -> JacobianCOO:
        return JacobianCOO(self.owned_node)


def pattern_matrix(pattern: CSRPattern, geometry: PatchGeometry) -> PETSc.Mat:
    """An AIJ matrix with exactly the nonzeros of ``pattern`` (the equations' entries, about
    10 a row) instead of the DMDA's 9-point box of both fields (18 a row), on the DMDA's
    layout and local-to-global map (so :func:`insert_jacobian` fills it like the box).

    For direct solves: a factorisation treats the box's explicit zeros as entries, and they
    only add fill. (The multigrid keeps the box: its ILU(0) smoothing and Galerkin products
    take their fill from those zeros, docs/numerics.md.)"""
    da = geometry.grid.da
    lgmap = da.getLGMap()
    rows = 2 * geometry.own[:, None] + np.arange(2)[None, :]
    rows = rows.ravel()                          # owned rows, in the DMDA's global order
    starts, ends = pattern.indptr[rows], pattern.indptr[rows + 1]
    counts = ends - starts
    take = np.repeat(starts - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + \
        np.arange(int(counts.sum()))
    cols = lgmap.apply(pattern.indices[take].astype(PETSc.IntType))
    indptr = np.concatenate([[0], np.cumsum(counts)]).astype(PETSc.IntType)
    n = rows.size
    M = PETSc.Mat().createAIJ(size=((n, PETSc.DECIDE), (n, PETSc.DECIDE)), bsize=2,
                              comm=da.getComm())
    M.setPreallocationCSR((indptr, cols.astype(PETSc.IntType)))
    M.setLGMap(lgmap, lgmap)
    M.setOption(PETSc.Mat.Option.NEW_NONZERO_ALLOCATION_ERR, True)
    return M


def insert_jacobian(J: PETSc.Mat, coo: JacobianCOO, p: Patch,
                    pattern: CSRPattern | None = None) -> CSRPattern:
    """Insert the collected triplets of patch ``p`` (duplicates summed, chain rule applied)
    into J and assemble it.

    ``pattern``: the :class:`CSRPattern` of an earlier assembly, reused when the triplets are
    the same list. Returns the pattern used."""
    if pattern is None or not pattern.matches(coo):
        pattern = CSRPattern(coo, p.geometry)
    J.zeroEntries()
    J.setValuesLocalCSR(pattern.indptr, pattern.indices, pattern.values(coo, p.ell, p.g),
                        addv=PETSc.InsertMode.ADD_VALUES)
    J.assemble()
    return pattern
