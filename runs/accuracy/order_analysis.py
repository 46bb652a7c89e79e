"""The analysis of two successive levels of the order study: restriction of the fine solution
to the coarse nodes, the exact partition of Q*_h - Q*_h/2 over the coarse control volumes and
its regions, the dual-weighted-residual attribution of its solution part, observed orders, and
the additivity of the x and z errors."""
from __future__ import annotations

import math

import numpy as np

from ngfpetsc import solver
from ngfpetsc.grid import G, V, dv_dstate, state_from_fields
from ngfpetsc.problem import HeapFlowProblem

from order_solves import FIXED


def restrict_z(a: np.ndarray) -> np.ndarray:
    """Fine rows (2 nz) to the coarse cell centres (nz): 4-point cubic, one-sided at the ends."""
    nz = a.shape[0] // 2
    out = 0.5 * (a[0::2] + a[1::2])
    k = np.arange(1, nz - 1)
    out[k] = (-a[2 * k - 1] + 9 * a[2 * k] + 9 * a[2 * k + 1] - a[2 * k + 2]) / 16
    out[0] = (5 * a[0] + 15 * a[1] - 5 * a[2] + a[3]) / 16
    out[-1] = (5 * a[-1] + 15 * a[-2] - 5 * a[-3] + a[-4]) / 16
    return out


def restrict(a: np.ndarray, rx: int, rz: int, log: bool = False) -> np.ndarray:
    if rx == 2:
        a = a[:, ::2]
    if rz == 2:
        a = np.exp(restrict_z(np.log(a))) if log else restrict_z(a)
    return a


def trap_weights(nx1: int, dx: float) -> np.ndarray:
    w = np.full(nx1, dx)
    w[0] = w[-1] = 0.5 * dx
    return w


def q_partition(vc, vf, rx, rz, W, H) -> np.ndarray:
    """Per coarse control volume: its share of Q*_c - Q*_f (the shares sum to the difference)."""
    nzc, nx1c = vc.shape
    dxc, dzc = W / (nx1c - 1), H / nzc
    cc = trap_weights(nx1c, dxc)[None, :] * dzc * vc
    nzf, nx1f = vf.shape
    dxf, dzf = W / (nx1f - 1), H / nzf
    cf_node = trap_weights(nx1f, dxf)[None, :] * dzf * vf
    if rz == 2:
        cf_node = cf_node[0::2] + cf_node[1::2]
    if rx == 2:
        cf = cf_node[:, ::2].copy()
        odd = cf_node[:, 1::2]
        cf[:, :-1] += 0.5 * odd
        cf[:, 1:] += 0.5 * odd
    else:
        cf = cf_node
    return (cc - cf) / W


def regions(x, z, W, H, z_stick):
    """A partition of the nodes: the wall columns by depth (top corner z < 1, slip zone, the
    stick-slip point z* +- 1, stick zone), the near-wall band x in (0, 1] (and its mirror),
    the surface band z < 1, the floor band z > H - 1 and the interior. A narrow column
    (W <= 4, the x-invariant case) gets the depth bands only."""
    X, Z = np.meshgrid(x, z)
    if W <= 4.0:
        surf, floor = Z < 1.0, Z > H - 1.0
        return {"surface z<1": surf, "floor z>H-1": floor, "interior": ~(surf | floor)}
    wall = (X == 0) | (X == W)
    near = ~wall & ((X <= 1.0) | (X >= W - 1.0))
    out = {"wall z<1 (top corner)": wall & (Z < 1.0)}
    if z_stick is None:
        out["wall 1<=z<5"] = wall & (Z >= 1.0) & (Z < 5.0)
        out["wall z>=5"] = wall & (Z >= 5.0)
    else:
        out["wall 1<=z<5"] = wall & (Z >= 1.0) & (Z < min(5.0, z_stick - 1.0))
        out["wall slip 5<=z<z*-1"] = wall & (Z >= 5.0) & (Z < z_stick - 1.0)
        out["wall |z-z*|<1 (stick-slip)"] = wall & (np.abs(Z - z_stick) < 1.0)
        out["wall stick z>z*+1"] = wall & (Z >= z_stick + 1.0)
    out["near wall x<=1, z<1"] = near & (Z < 1.0)
    out["near wall x<=1, z>=1"] = near & (Z >= 1.0)
    rest = ~(wall | near)
    out["surface z<1"] = rest & (Z < 1.0)
    out["floor z>H-1"] = rest & (Z > H - 1.0)
    out["interior"] = rest & (Z >= 1.0) & (Z <= H - 1.0)
    return out


def dwr(coarse: dict, vr: np.ndarray, gr: np.ndarray):
    """Per-row share -lambda_r tau_r of Q_c(v_c) - Q_c(R v_f), on the stored (half) grid;
    returns (share, grid, lambda, tau), arrays (nz, ncols, 2)."""
    import scipy.sparse as sps
    import scipy.sparse.linalg as spl
    sc = coarse["_scene"]
    g_ = sc.geometry
    grid = solver.scene_grid(sc, g_.H, g_.dx, g_.dz)
    prob = HeapFlowProblem(sc, grid)
    nc, nz = grid.ncols, grid.nz

    def vec(v, g):
        X = grid.da.createGlobalVec()
        a = X.getArray().reshape(nz, nc, 2)
        a[..., V], a[..., G] = state_from_fields(v[:, :nc], g[:, :nc])
        return X

    Xc, Xr = vec(coarse["_v"], coarse["_g"]), vec(vr, gr)
    p, coo, pattern = prob.jacobian_triplets(Xc)
    n = 2 * nc * nz
    J = sps.csr_matrix((pattern.values(coo, p.ell, p.g), pattern.indices, pattern.indptr),
                       shape=(n, n))
    pr, _ = prob.evaluate(Xr)
    tau = pr.owned_rows(pr.R)
    dx, dz, W = grid.dx, grid.dz, grid.W
    if grid.mirror:                     # Q* of the full width from the stored half
        w = np.full(nc, 2 * dx)
        w[0], w[-1] = dx, dx
    else:
        w = trap_weights(nc, dx)
    ell = Xc.getArray().reshape(nz, nc, 2)[..., V]
    a_, b_ = dv_dstate(ell, coarse["_g"][:, :nc])
    q = np.zeros((nz, nc, 2))
    q[..., V], q[..., G] = w * dz / W * a_, w * dz / W * b_
    lam = spl.spsolve(J.T.tocsc(), q.ravel()).reshape(nz, nc, 2)
    for obj in (Xc, Xr):
        obj.destroy()
    return -(lam * tau), grid, lam, tau


def order(a, b):
    if a is None or b is None or a == 0 or b == 0 or not (math.isfinite(a) and math.isfinite(b)):
        return None
    return math.log2(abs(a) / abs(b))


def compare(coarse: dict, fine: dict, z_stick, with_dwr: bool) -> dict:
    W, H = coarse["_scene"].geometry.W, coarse["_scene"].geometry.H
    rx = round((fine["_x"].size - 1) / (coarse["_x"].size - 1))
    rz = round(fine["_z"].size / coarse["_z"].size)
    vc, vf = coarse["_v"], fine["_v"]
    vr = restrict(vf, rx, rz)
    d = vc - vr
    j, i = np.unravel_index(int(np.argmax(np.abs(d))), d.shape)
    x, z = coarse["_x"], coarse["_z"]
    out = {"h": coarse["spacing"], "h_fine": fine["spacing"],
           "dQ": coarse["Q_star"] - fine["Q_star"], "dv_max": coarse["v_max"] - fine["v_max"],
           "dv_points": {k: coarse["points"][k] - fine["points"][k] for k in coarse["points"]},
           "max_dv": float(np.abs(d).max()), "max_dv_at": [float(x[i]), float(z[j])]}
    part = q_partition(vc, vf, rx, rz, W, H)
    regs = regions(x, z, W, H, z_stick)
    out["dQ_regions"] = {k: float(part[m].sum()) for k, m in regs.items()}
    out["dQ_pos"], out["dQ_neg"] = float(part[part > 0].sum()), float(part[part < 0].sum())
    dxc, dzc = W / (x.size - 1), H / z.size
    Q_r = float((trap_weights(x.size, dxc)[None, :] * dzc * vr).sum() / W)
    out["dQ_solution"] = coarse["Q_star"] - Q_r
    out["dQ_quadrature"] = Q_r - fine["Q_star"]
    if with_dwr:
        share, grid, _, _ = dwr(coarse, vr, restrict(fine["_g"], rx, rz, log=True))
        nc = grid.ncols
        half = {k: m[:, :nc] for k, m in regs.items()}
        out["dwr_check"] = float(share.sum())
        out["dwr"] = {k: {"v rows": float(share[..., 0][m].sum()),
                          "g rows": float(share[..., 1][m].sum())} for k, m in half.items()}
        out["dwr"]["all"] = {"v rows": float(share[..., 0].sum()),
                             "g rows": float(share[..., 1].sum())}
    return out


def add_orders(pairs: list[dict]):
    for a, b in zip(pairs, pairs[1:]):
        b["p_Q"] = order(a["dQ"], b["dQ"])
        b["p_v_max"] = order(a["dv_max"], b["dv_max"])
        b["p_max_dv"] = order(a["max_dv"], b["max_dv"])
        b["p_points"] = {k: order(a["dv_points"][k], b["dv_points"][k]) for k in a["dv_points"]}
        b["p_regions"] = {k: order(a["dQ_regions"][k], b["dQ_regions"].get(k))
                          for k in a["dQ_regions"] if k in b["dQ_regions"]}
        b["p_solution"] = order(a["dQ_solution"], b["dQ_solution"])
        b["p_quadrature"] = order(a["dQ_quadrature"], b["dQ_quadrature"])
        if "dwr" in a and "dwr" in b:
            b["p_dwr"] = {k: {f: order(a["dwr"][k][f], b["dwr"][k][f])
                              for f in ("v rows", "g rows")}
                          for k in a["dwr"] if k in b["dwr"]}


def additivity(levels: dict) -> list[dict]:
    """Q(h, h) against Q(h, 0.5) + Q(0.5, h) - Q(0.5, 0.5): the x and z errors add up."""
    iso = {lv["spacing"][0]: lv for lv in levels.get("iso", []) if lv.get("converged")}
    xl = {lv["spacing"][0]: lv for lv in levels.get("x", []) if lv.get("converged")}
    zl = {lv["spacing"][1]: lv for lv in levels.get("z", []) if lv.get("converged")}
    base = iso.get(FIXED)
    rows = []
    for h in sorted(iso, reverse=True):
        if h in xl and h in zl and base:
            rows.append({"h": h, "Q_iso": iso[h]["Q_star"],
                         "E_x": xl[h]["Q_star"] - base["Q_star"],
                         "E_z": zl[h]["Q_star"] - base["Q_star"],
                         "mixed": (iso[h]["Q_star"] - xl[h]["Q_star"] - zl[h]["Q_star"]
                                   + base["Q_star"])})
    for a, b in zip(rows, rows[1:]):
        b["dQ_iso"] = a["Q_iso"] - b["Q_iso"]
        b["dQ_x"] = a["E_x"] - b["E_x"]
        b["dQ_z"] = a["E_z"] - b["E_z"]
        b["d_mixed"] = a["mixed"] - b["mixed"]
        b["p_iso"], b["p_x"] = None, None
    for a, b in zip(rows[1:], rows[2:]):
        b["p_iso"] = order(a["dQ_iso"], b["dQ_iso"])
        b["p_x"] = order(a["dQ_x"], b["dQ_x"])
        b["p_z"] = order(a["dQ_z"], b["dQ_z"])
        b["p_x_plus_z"] = order(a["dQ_x"] + a["dQ_z"], b["dQ_x"] + b["dQ_z"])
    return rows
