"""The grid: a PETSc DMDA with two fields per point, ``v`` (velocity) and ``g`` (fluidity).

Layout (all lengths in grain diameters d)::

    x: vertex-centred, nodes x_i = i dx, i = 0..Nx   (x_0 = 0 and x_Nx = W are ON the walls)
    z: cell-centred,   nodes z_j = (j + 1/2) dz, j = 0..Nz-1   (free surface z = 0 and floor
                       z = H are faces: no node sits where P = 0)

Unknowns per node: field ``v`` stores ell = v / g and field ``g`` stores ln g (see
:func:`fields_from_state`); the fields keep the names of the equations their rows hold.

Each node owns the control volume [x_i - dx/2, x_i + dx/2] x [z_j - dz/2, z_j + dz/2] cut to
the channel, so wall nodes own half cells. Wall nodes carry the wall slip velocity, on which the
friction complementarity acts. The stencil is a star of width 2: the interior scheme only needs
the 4 nearest neighbours, the one-sided second-order gradients on boundary rows reach 2 nodes in.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from petsc4py import PETSc

from . import parallel

V, G = 0, 1  # field numbers inside a DMDA point
FIELDS = ("v", "g")


def fields_from_state(ell, lng):
    """Physical fields (v, g) from the two stored unknowns of a node.

    The DMDA stores ``ell`` (field ``v``) and ``ln g`` (field ``g``)::

        g = exp(ln g),     v = ell h(g),     h(g) = g g_c / (g + g_c),   g_c = TAIL_FLUIDITY

    In the creeping tail (g << g_c) this is v = ell g: ell = v / g is a length (in d). In simple
    shear gdot = mu g, so v / g = mu v / gdot, and in an exponential tail v ~ exp(-z / lambda)
    it is mu lambda = O(1). Both unknowns stay O(1) where v and g decay over tens of decades,
    and a Newton step that changes ln g by delta at fixed ell scales v by exp(delta): the local
    magnitude of the tail is one direction of the step, instead of a huge additive correction
    to v that the line search must cut. mu = |grad v| / g and the shear stress (P/g) grad v do
    not change under a common scale of v and g, so the tail equations are well scaled in
    (ell, ln g). In the flowing layer (g >> g_c) ell = v / g_c is the velocity itself, up to
    the constant: there ell = v / g would couple the two unknowns for nothing (near the free
    surface v / g is not even smooth). Any g_c from 1e-4 to 1e-2 gave the same iteration
    counts on the paper cases.
    ``v >= 0`` is ``ell >= 0`` (g > 0 by construction), so the wall bounds keep their form.
    """
    with np.errstate(over="ignore", invalid="ignore"):   # trial points: the pre-check rejects inf
        g = np.exp(lng)
        return ell * _h(g), g


TAIL_FLUIDITY = 1e-2   # g_c: below it ell scales like v / g, above it like v / g_c


def _h(g):
    """h(g) = g g_c / (g + g_c): 1/h = 1/g + 1/g_c."""
    return g * TAIL_FLUIDITY / (g + TAIL_FLUIDITY)


def dv_dstate(ell, g):
    """(dv/d ell, dv/d ln g) of v = ell h(g), for the chain rule of the Jacobian."""
    h = _h(g)
    return h, ell * h * TAIL_FLUIDITY / (g + TAIL_FLUIDITY)


def state_from_fields(v, g):
    """Stored unknowns (ell, ln g) = (v / h(g), ln g) from the physical fields; see
    :func:`fields_from_state`. Needs g > 0.

    >>> ell, lng = state_from_fields(np.array([2.0e-30]), np.array([1.0e-30]))
    >>> round(float(ell[0]), 6), round(float(lng[0]), 4)     # tail: ell = v / g
    (2.0, -69.0776)
    >>> v, g = fields_from_state(*state_from_fields(np.array([3.0]), np.array([0.5])))
    >>> round(float(v[0]), 12), round(float(g[0]), 12)
    (3.0, 0.5)
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        return v / _h(g), np.log(g)


def fluidity_falls_linearly(ell, lng, d_ell, d_lng):
    """The state (ell, ln g) + (d_ell, d_lng), with the nodes where the step lowers ln g moved
    linearly in the physical fields instead: (v, g) + (dv, dg), the same tangent step::

        dv = (dv/d ell) d_ell + (dv/d ln g) d_lng,     dg = g d_lng

    A Newton step in ln g lowers ln g by at most one e-fold on a row linear in g
    (ln g + (g* - g) / g >= ln g - 1, docs/numerics.md, "The e-fold bound"), where the step in
    g lands on the row's own solution g*. In the creeping tail every row is homogeneous of
    degree one in (v, g) (mu = |grad v| / g does not change under a common scale), so v must
    move with g: g moved alone changes mu. Nodes whose linear g would not be positive
    (1 + d_lng <= 0) and nodes where ln g rises keep the step in (ell, ln g). (So the fall is
    not monotone in d_lng: it grows without bound as d_lng -> -1 from above and is d_lng below.
    A fall capped at K e-folds, continuous there, gave the same 6 second-order steps on
    W = 142, 0.5 d for K = 3 to 40 and nearly the same robustness matrix for K = 10: one-off,
    not kept, docs/numerics.md.) Returns new arrays.
    """
    ell_new, lng_new = ell + d_ell, lng + d_lng
    fall = np.flatnonzero((d_lng < 0.0) & (d_lng > -1.0))
    e, s, de, ds = ell[fall], lng[fall], d_ell[fall], d_lng[fall]
    v, g = fields_from_state(e, s)
    dv_dell, dv_dlng = dv_dstate(e, g)
    ell_new[fall], lng_new[fall] = state_from_fields(v + dv_dell * de + dv_dlng * ds,
                                                     g * (1.0 + ds))
    return ell_new, lng_new


@dataclass(frozen=True)
class Grid:
    """Geometry of the discretisation plus the DMDA that distributes it.

    ``mirror``: only the half width x <= W/2 is stored and solved. The node column
    i = nx / 2 lies on the centre line, a symmetry line (no flux through it, dv/dx = 0 there);
    like a wall column it owns a half cell. A mirror-symmetric scene (equal walls) has a
    symmetric discrete solution, whose half is the solution of the half-width problem:
    the equations of the columns i < nx / 2 are the same, and those of the centre column are
    half of the full-width ones. ``nx``, ``x`` and :meth:`gather` always describe the full width.
    """

    W: float
    H: float
    nx: int  # number of x intervals (Nx) across the full width; nodes i = 0..nx
    nz: int  # number of z cells; nodes j = 0..nz-1
    da: PETSc.DMDA
    mirror: bool = False

    @property
    def dx(self) -> float:
        return self.W / self.nx

    @property
    def dz(self) -> float:
        return self.H / self.nz

    @property
    def ncols(self) -> int:
        """Node columns stored in the DMDA (:func:`node_columns`)."""
        return node_columns(self.nx, self.mirror)

    @property
    def x(self) -> np.ndarray:
        """Node abscissae of the full width, shape (nx + 1,); the stored columns are the first
        ``ncols`` of them."""
        return np.linspace(0.0, self.W, self.nx + 1)

    @property
    def z(self) -> np.ndarray:
        """Node depths (cell centres), shape (nz,)."""
        return (np.arange(self.nz) + 0.5) * self.dz

    def is_wall(self, i):
        """True for the node columns on a side wall (x = 0, and x = W unless mirrored)."""
        i = np.asarray(i)
        return (i == 0) | (i == self.nx)

    def is_centre(self, i):
        """True for the symmetry column x = W/2 of a mirrored grid."""
        i = np.asarray(i)
        return np.logical_and(self.mirror, i == self.nx // 2)

    def cv_width(self, i):
        """Width of the control volume of node column i (dx/2 on the walls and on the
        symmetry line)."""
        i = np.asarray(i)
        half = self.is_wall(i) | self.is_centre(i)
        return np.where(half, 0.5 * self.dx, self.dx)

    @property
    def dofs(self) -> int:
        """Unknowns of the stored (solved) grid."""
        return 2 * self.ncols * self.nz

    def gather(self, vec: PETSc.Vec, to_all: bool = False):
        """A DMDA vector as a full-width array of shape (nz, nx + 1, 2): on rank 0 (None on the
        others), or on every rank with ``to_all``. A mirrored grid's half is reflected about
        x = W/2. Collective."""
        nat = self.da.createNaturalVec()
        self.da.globalToNatural(vec, nat)
        scatter, seq = (PETSc.Scatter.toAll if to_all else PETSc.Scatter.toZero)(nat)
        scatter.scatter(nat, seq, addv=PETSc.InsertMode.INSERT, mode=PETSc.ScatterMode.FORWARD)
        out = None
        if to_all or self.da.getComm().getRank() == 0:
            out = seq.getArray().reshape(self.nz, self.ncols, 2).copy()
            if self.mirror:
                out = np.concatenate([out, out[:, -2::-1]], axis=1)
        for obj in (scatter, seq, nat):
            obj.destroy()
        return out


def gather_fields(grid: Grid, X: PETSc.Vec):
    """:meth:`Grid.gather` of a state vector, as the physical fields [v, g] (from the stored
    ell, ln g): array (nz, nx + 1, 2) on rank 0, None on the others. Collective."""
    u = grid.gather(X)
    if u is not None:
        u[..., V], u[..., G] = fields_from_state(u[..., V], u[..., G])
    return u


def can_mirror(W: float, dx: float) -> bool:
    """A node lies on the centre line x = W/2 (W/dx even), so the half width can be solved."""
    return int(round(W / dx)) % 2 == 0


def half_width(symmetry: str, W: float, dx: float) -> bool:
    """Whether a grid of spacing dx solves the half width: ``geometry.symmetry = "auto"``
    (equal walls) and a node on the centre line (:func:`can_mirror`).

    >>> half_width("auto", 19.0, 0.5), half_width("auto", 19.0, 1.0), half_width("none", 4.0, 1.0)
    (True, False, False)
    """
    return symmetry == "auto" and can_mirror(W, dx)


def node_columns(nx: int, mirror: bool) -> int:
    """Node columns stored: nx + 1 across the width, nx / 2 + 1 on the half width (its last
    column the centre line)."""
    return nx // 2 + 1 if mirror else nx + 1


def create_grid(W: float, H: float, dx: float, dz: float, comm=None,
                mirror: bool = False) -> Grid:
    """Build the DMDA for a W x H channel with spacings (dx, dz); ``mirror``: the half width.

    The sizes are read back from the DMDA after ``setFromOptions`` (``-da_refine`` changes
    them). Every rank must own at least 2 node columns and 2 node rows (the one-sided boundary
    gradients reach 2 nodes in); the error says how many ranks fit.
    """
    comm = comm or PETSc.COMM_WORLD
    nx = int(round(W / dx))
    nz = int(round(H / dz))
    if mirror and nx % 2:
        raise ValueError(f"a mirrored grid needs an even W/dx (got {W:g}/{dx:g} = {nx})")
    ncols = node_columns(nx, mirror)
    da = PETSc.DMDA().create(
        dim=2, dof=2, sizes=(ncols, nz), stencil_type=PETSc.DMDA.StencilType.STAR,
        stencil_width=2, boundary_type=(PETSc.DM.BoundaryType.NONE,) * 2, comm=comm,
        setup=False)
    da.setFromOptions()
    da.setUp()
    for f, name in enumerate(FIELDS):
        da.setFieldName(f, name)
    cols, nz = da.getSizes()[:2]
    nx = 2 * (cols - 1) if mirror else cols - 1
    (xs, xe), (ys, ye) = da.getRanges()
    small = parallel.smallest(comm, min(xe - xs, ye - ys))
    if small < 2:
        raise ValueError(f"grid of {cols} x {nz} nodes is too small for {comm.getSize()} ranks: "
                         "every rank needs at least 2 node columns and rows")
    return Grid(W=W, H=H, nx=nx, nz=nz, da=da, mirror=mirror)
