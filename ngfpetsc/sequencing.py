"""Grid sequencing: solve on coarser grids first and interpolate each solution to the next grid.

Levels are the target spacings times 2^k (both dx and dz doubled), as long as the coarser grid
still divides W and H into whole intervals, has at least 8 intervals each way, and its spacing
stays at or below ``coarsest`` (0.5 d by default: the non-local length A d must stay resolved).

Interpolation is bilinear in (x, z) of the stored unknowns ell and ln g (see ``grid``), on the
coarse nodes extended to the free surface by linear extrapolation of both, to the floor by
ell = v = 0 and ln g held constant (``prolong``).
"""
from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from .grid import G, V, Grid, fields_from_state, state_from_fields


def levels(W: float, H: float, dx: float, dz: float, coarsest: float = 0.5) -> list[tuple]:
    """Spacings (dx, dz) from coarsest to the target.

    >>> levels(19.0, 20.0, 0.125, 0.125)
    [(0.5, 0.5), (0.25, 0.25), (0.125, 0.125)]
    >>> levels(4.0, 5.0, 0.5, 0.5)
    [(0.5, 0.5)]

    Where doubling stops short of ``coarsest`` (0.4 d on W = 142: 0.8 d does not divide 142),
    the grid at ``coarsest`` itself goes first when it fits: ``prolong`` interpolates between
    any two grids, and a cold start on the fine grid costs far more (W = 142, H = 140 at 0.4 d:
    99 Newton iterations and 515 s cold).

    >>> levels(142.0, 140.0, 0.4, 0.4, coarsest=1.0)
    [(1.0, 1.0), (0.4, 0.4)]
    >>> levels(142.0, 140.0, 1 / 3, 1 / 3, coarsest=1.0)[:2]
    [(1.0, 1.0), (0.6666666666666666, 0.6666666666666666)]
    """
    def fits(cx, cz):
        nx, nz = W / cx, H / cz
        whole = abs(nx - round(nx)) < 1e-9 * nx and abs(nz - round(nz)) < 1e-9 * nz
        return whole and round(nx) >= 8 and round(nz) >= 8

    out = [(dx, dz)]
    while True:
        cx, cz = 2 * out[0][0], 2 * out[0][1]
        if not fits(cx, cz) or max(cx, cz) > coarsest:
            break
        out.insert(0, (cx, cz))
    f = coarsest / max(out[0])
    if f >= 1.5 and fits(out[0][0] * f, out[0][1] * f):
        out.insert(0, (out[0][0] * f, out[0][1] * f))
    return out


def prolong(coarse: Grid, Xc: PETSc.Vec, fine: Grid) -> PETSc.Vec:
    """Interpolate a coarse solution onto the owned part of a new global vector of ``fine``.

    The stored unknowns ell and ln g are interpolated, not v: in the creeping tail v falls by
    a decade or more per cell, and a linear interpolant of v there is wrong by O(1) at every
    new node (the fine-grid start then has pointwise error 1 in the whole tail and Newton
    crawls), while ell = v / h(g) is O(1) and smooth and v = ell h(g) follows g's decay.
    """
    u = coarse.gather(Xc, to_all=True)
    ell, lg = u[..., V], u[..., G]
    z_ext = np.concatenate([[0.0], coarse.z, [coarse.H]])
    ell_ext = np.vstack([1.5 * ell[0] - 0.5 * ell[1], ell, np.zeros(coarse.nx + 1)])
    lg_ext = np.vstack([1.5 * lg[0] - 0.5 * lg[1], lg, lg[-1]])
    (xs, ys), (xm, ym) = fine.da.getCorners()
    Xf = fine.da.createGlobalVec()
    a = Xf.getArray().reshape(ym, xm, 2)
    zf, xf = fine.z[ys:ys + ym], fine.x[xs:xs + xm]
    a[..., V] = bilinear(z_ext, coarse.x, ell_ext, zf, xf)
    a[..., G] = bilinear(z_ext, coarse.x, lg_ext, zf, xf)
    return Xf


def _linear_weights(coarse: np.ndarray, fine: np.ndarray):
    """(left index, weight of the right node) of linear interpolation from the increasing
    nodes ``coarse`` at ``fine`` (inside [coarse[0], coarse[-1]])."""
    slack = 1e-9 * (coarse[-1] - coarse[0])      # (round-off of the nodes' coordinates)
    assert coarse.size >= 2 and coarse[0] - slack <= fine.min() \
        and fine.max() <= coarse[-1] + slack, "linear interpolation inside the coarse nodes only"
    left = np.clip(np.searchsorted(coarse, fine, side="right") - 1, 0, coarse.size - 2)
    return left, (fine - coarse[left]) / (coarse[left + 1] - coarse[left])


def bilinear(zc: np.ndarray, xc: np.ndarray, values: np.ndarray, zf: np.ndarray,
             xf: np.ndarray) -> np.ndarray:
    """The bilinear interpolant of ``values`` (len(zc), len(xc)) on the tensor grid zc x xc,
    at the tensor grid zf x xf: linear in x along every coarse row, then linear in z.

    >>> bilinear(np.array([0.0, 1.0]), np.array([0.0, 2.0]), np.array([[0.0, 2.0], [1.0, 3.0]]),
    ...          np.array([0.5]), np.array([1.0])).tolist()
    [[1.5]]
    """
    ix, wx = _linear_weights(xc, xf)
    rows = values[:, ix] * (1.0 - wx) + values[:, ix + 1] * wx
    iz, wz = _linear_weights(zc, zf)
    return rows[iz] * (1.0 - wz)[:, None] + rows[iz + 1] * wz[:, None]


FIRST_DEPTH = 20.0
"""The shallowest layer (d) of a continuation in depth; layers no deeper are solved directly."""


def depth_steps(H: float, dz: float, first: float = FIRST_DEPTH) -> list[float]:
    """Layer depths for continuation in depth: first, 2 first, 4 first, ..., H (whole cells).

    >>> depth_steps(140.0, 1.0)
    [20.0, 40.0, 80.0, 140.0]
    >>> depth_steps(20.0, 0.5)
    [20.0]
    """
    out = []
    h = first
    while h < H:
        out.append(round(h / dz) * dz)
        h *= 2.0
    return out + [H]


def extend_depth(short: Grid, Xs: PETSc.Vec, deep: Grid, margin: float = 3.0) -> PETSc.Vec:
    """Initial guess on a deeper layer (same spacing) from a solution on a shallower one.

    Rows down to ``margin`` above the old floor are kept; below, ln g and ln v continue along
    the straight line (in depth) through the rows ``margin`` and ``2 margin`` above the old floor:
    the exponential creeping tail carried on into the new depth. Wall nodes that stick (v = 0)
    stay at 0.
    """
    u = short.gather(Xs, to_all=True)
    dz = short.dz
    m = max(2, int(round(margin / dz)))
    j0 = max(short.nz - 1 - m, m)
    ja = j0 - m
    v, g = fields_from_state(u[..., V], u[..., G])
    with np.errstate(divide="ignore"):
        lg = np.log(g)
    slope_g = np.minimum((lg[j0] - lg[ja]) / (m * dz), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        lv0, lva = np.log(v[j0]), np.log(v[ja])
        flowing = (v[j0] > 0) & (v[ja] > 0)
        slope_v = np.where(flowing, np.minimum((lv0 - lva) / (m * dz), 0.0), 0.0)
    (xs, ys), (xm, ym) = deep.da.getCorners()
    jj = ys + np.arange(ym)
    keep = jj <= j0
    depth = (jj - j0)[:, None] * dz
    Xd = deep.da.createGlobalVec()
    a = Xd.getArray().reshape(ym, xm, 2)
    cols = slice(xs, xs + xm)
    g_ext = lg[j0, cols] + slope_g[cols] * depth
    v_ext = np.where(flowing[cols],
                     np.exp(np.where(flowing, lv0, 0.0)[cols] + slope_v[cols] * depth), 0.0)
    old = np.clip(jj, 0, short.nz - 1)
    lg_new = np.where(keep[:, None], lg[old][:, cols], g_ext)
    v_new = np.where(keep[:, None], v[old][:, cols], v_ext)
    a[..., V], a[..., G] = state_from_fields(v_new, np.exp(lg_new))
    return Xd
