"""Why Q* of the paper scene W = 19, H = 20, 28 deg shows an observed order near 1 (issue 13,
item 2), and which parts of the scheme set its grid error.

    python runs/accuracy/order_study.py [--no-finest] [--quick] [--no-experiments]

Every solve runs in this process (``ngfpetsc.solver.solve``, pointwise_rtol 1e-10, one rank).
Ladders, each refined by halving:

* ``iso``: dx = dz = h (0.5 ... 0.0625 d; the paper scene also 0.03125 and 0.015625 d, the last
  about 130 s and 5.5 GB, left out with ``--no-finest``);
* ``x``:   dx = h, dz = 0.5 d fixed (the error of the x discretisation alone);
* ``z``:   dz = h, dx = 0.5 d fixed (the error of the z discretisation alone).

Variants: the paper scene; frictionless walls (x-invariant: one narrow column W = 2 d, z ladder
to 1/64 d); walls that slide everywhere (mu_w = 0.1: no stick zone); theta = 26 deg (the
stick-slip point at z = 11.7 d); W = 40 d.

For each pair of successive levels (coarse h, fine h/2), with p = log2(|d_h| / |d_h/2|):

* the difference of Q*, v_max, and v at fixed points (x = 0, 1, W/2 at z = 1, 5, 10; cubic
  interpolation in z) and their orders;
* the max norm of v_h - R v_h/2 on the coarse nodes (R: injection in x, 4-point cubic to the
  cell centre in z) and where it sits;
* the exact partition of Q*_h - Q*_h/2 over the coarse control volumes (the fine control
  volumes tile the coarse ones), summed by region, with its positive and negative parts;
* the split of Q*_h - Q*_h/2 into a solution part Q_h(v_h) - Q_h(R v_h/2) and a quadrature part
  Q_h(R v_h/2) - Q_h/2(v_h/2);
* for coarse h >= 0.0625 d, a dual-weighted-residual attribution of the solution part to its
  sources: tau = F_h(R u_h/2) is the coarse residual of the restricted fine solution (the local
  truncation error), lambda solves J_h^T lambda = dQ_h/du, and -lambda_r tau_r is the share of
  row r; summed by region and by equation (v rows, g rows). The sum reproduces the solution part
  (column ``dwr_check``);
* the x and z ladders against the iso ladder: E_x(h) + E_z(h) + mixed = the iso error.

Experiments on the paper scene (``--no-experiments`` skips them; ngfpetsc is not changed, the
terms are monkeypatched inside this process and restored):

* E0: the wall v rows' DWR share of the x ladder split into the half-cell's z faces, its x face
  and the rest;
* E1: sqrt(P) in the fluidity source S(mu, P) taken at the node (``local_relaxation_nodal``,
  the midpoint rule, ``solver.source_sqrt_P = "node"``) instead of the scheme's exact
  control-volume mean; D = Q*(scheme) - Q*(E1) isolates the midpoint rule's error at the free
  surface (about -0.0218 h^1.5). The study of the scheme with the nodal value as the scheme is
  ``results/order_study_node_sqrtP.{md,json}`` (measured before the cell mean was adopted);
* E2: a quadratic face fluidity on the wall x faces (``shear_flux_wall_face_g``).

Writes ``runs/accuracy/results/order_study.json`` and ``order_study.md`` (atomically) and
prints the markdown.
"""
from __future__ import annotations

import argparse
import gc
import json
import math
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

from ngfpetsc.assembly import CSRPattern  # noqa: E402
from ngfpetsc import solver  # noqa: E402
from ngfpetsc.grid import G, V, dv_dstate, state_from_fields  # noqa: E402
from ngfpetsc.output import atomic_path, collect  # noqa: E402
from ngfpetsc.problem import HeapFlowProblem  # noqa: E402
from ngfpetsc.scene import load_scene  # noqa: E402

SCENE = ROOT / "runs/paper/fig2_theta28.0.toml"
RTOL = 1e-10
H_ISO = [0.5, 0.25, 0.125, 0.0625]
H_1D = [0.5, 0.25, 0.125, 0.0625, 0.03125]
FIXED = 0.5            # the spacing held fixed in the x and z ladders
DWR_MIN_H = 0.0625     # the dual-weighted-residual attribution for coarse h >= this

VARIANTS = {
    # name: (overrides, {ladder: spacings}, description)
    "paper": ({}, {"iso": H_ISO + [0.03125], "x": H_1D, "z": H_1D},
              "W = 19, H = 20, 28 deg, mu_w = 0.32 (stick below z = 14.0)"),
    "frictionless": ({"effects.walls": "frictionless", "effects.mu_w": None, "geometry.W": 2.0},
                     {"z": H_1D + [0.015625]},
                     "frictionless walls, x-invariant (one column, W = 2 d), 28 deg"),
    "slide_mu_w_0.1": ({"effects.mu_w": 0.1}, {"iso": H_ISO, "x": H_1D, "z": H_1D},
                       "mu_w = 0.1: the walls slide at every depth (no stick zone)"),
    "theta_26": ({"control.theta_deg": 26.0}, {"iso": H_ISO, "x": H_1D, "z": H_1D},
                 "theta = 26 deg (stick below z = 11.7)"),
    "W_40": ({"geometry.W": 40.0}, {"iso": H_ISO, "x": H_1D, "z": H_1D},
             "W = 40 d, 28 deg (wider: the walls matter less)"),
}


# --------------------------------------------------------------------------------------------
# solves
# --------------------------------------------------------------------------------------------
def scene_for(overrides: dict, spacing):
    sets = [f"geometry.spacing={json.dumps(spacing)}", f"solver.pointwise_rtol={RTOL}"]
    for k, v in overrides.items():
        sets.append(f"{k}=" if v is None else f"{k}={json.dumps(v)}")
    return load_scene(SCENE, sets)


def spacing_of(ladder: str, h: float):
    return {"iso": [h, h], "x": [h, FIXED], "z": [FIXED, h]}[ladder]


def solve_level(overrides: dict, spacing) -> dict:
    sc = scene_for(overrides, spacing)
    t0 = time.perf_counter()
    sol = solver.solve(sc, verbose=False)
    wall = time.perf_counter() - t0
    row = {"spacing": spacing, "converged": bool(sol.converged), "reason": sol.reason,
           "solve_s": round(wall, 2), "newton": int(sol.snes_its_total)}
    if sol.converged:
        d = collect(sol)
        s = d["scalars"]
        row.update({"Q_star": s["Q_star"], "v_max": s["v_max"]})
        w = (d["walls"] or {}).get("left")
        row["stick_from_depth"] = w["stick_from_depth"] if w else None
        row["_x"], row["_z"], row["_v"], row["_g"] = d["x"], d["z"], d["v"], d["g"]
        row["_scene"] = sc
        row["points"] = fixed_points(d["x"], d["z"], d["v"], sc.geometry.W, sc.geometry.H)
    sol = None
    gc.collect()
    return row


def point_list(W, H):
    return [(x, z) for x in (0.0, 1.0, 0.5 * W) for z in (1.0, 5.0, 10.0) if z < H and x <= W]


def fixed_points(x, z, v, W, H) -> dict:
    """v at fixed (x, z): x is a node of every grid here; cubic Lagrange in z."""
    out = {}
    for xp, zp in point_list(W, H):
        i = int(round(xp / (x[1] - x[0])))
        k = int(np.clip(np.searchsorted(z, zp) - 2, 0, z.size - 4))
        zz, vv = z[k:k + 4], v[k:k + 4, i]
        val = 0.0
        for a in range(4):
            la = np.prod([(zp - zz[b]) / (zz[a] - zz[b]) for b in range(4) if b != a])
            val += la * vv[a]
        out[f"v({xp:g},{zp:g})"] = float(val)
    return out


# --------------------------------------------------------------------------------------------
# comparison of two successive levels
# --------------------------------------------------------------------------------------------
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
    p, coo = prob.evaluate(Xc, jacobian=True)
    n = 2 * nc * nz
    pattern = CSRPattern(coo, p.geometry)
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


# --------------------------------------------------------------------------------------------
# experiments (monkeypatched terms, restored afterwards; ngfpetsc itself is not changed)
# --------------------------------------------------------------------------------------------
@contextmanager
def patched(module, name: str, func):
    old = getattr(module, name)
    setattr(module, name, func)
    try:
        yield
    finally:
        setattr(module, name, old)


def local_relaxation_nodal(original):
    """EXPERIMENT: ``fluidity.local_relaxation`` (``original``) with the nodal sqrt(P) in the
    source S(mu, P) (its ``cell_mean = False``) instead of the exact control-volume mean,
    sqrt(phi cos theta) (2/3) (z+^1.5 - z-^1.5) / dz: the midpoint rule, which misses the
    sqrt(z) singularity at the free surface by -zeta(-1/2, 1/2) dz^1.5 = 0.061 dz^1.5 per unit
    width. The term is ngfpetsc's own."""
    def term(p, m, coo=None, cell_mean=True):
        original(p, m, coo, cell_mean=False)
    return term


def shear_flux_wall_face_g(p, coo=None):
    """EXPERIMENT: ``momentum.shear_flux`` with the face fluidity of the x face next to each wall
    taken from the quadratic through the wall node and the next two, (3 g_0 + 6 g_1 - g_2) / 8,
    instead of the mean (g_0 + g_1) / 2 (the near-wall fluidity layer has |g_xx| up to 0.7)."""
    f = p.faces
    ga, gb = p.g[f.a], p.g[f.b]
    gbar = 0.5 * (ga + gb)
    ia, ib = p.i[f.a], p.i[f.b]
    xface = (f.b - f.a) == 1
    left, right = xface & (ia == 0), xface & (ib == p.grid.nx)
    wall_face = left | right
    third = np.where(left, f.b + 1, np.where(right, f.a - 1, 0))
    w_a, w_b = np.where(left, 3 / 8, 6 / 8), np.where(left, 6 / 8, 3 / 8)
    gq = np.where(wall_face, w_a * ga + w_b * gb - p.g[third] / 8, gbar)
    use = wall_face & (gq > 0.25 * np.minimum(ga, gb))
    wa, wb = np.where(use, w_a, 0.5), np.where(use, w_b, 0.5)
    w3 = np.where(use, -1 / 8, 0.0)
    gf = np.where(use, gq, gbar)
    c = f.P * f.ratio / gf
    D = c * (p.v[f.a] - p.v[f.b])
    p.add_flux(V, f, D)
    if coo is None:
        return
    dDdg = -D / gf
    ra, rb = 2 * f.a + V, 2 * f.b + V
    g3 = 2 * third + G
    for row, sign in ((ra, 1.0), (rb, -1.0)):
        coo.add(row, ra, sign * c)
        coo.add(row, rb, -sign * c)
        coo.add(row, 2 * f.a + G, sign * dDdg * wa)
        coo.add(row, 2 * f.b + G, sign * dDdg * wb)
        coo.add(row[wall_face], g3[wall_face], (sign * dDdg * w3)[wall_face])


def wall_row_split(c: dict, f: dict, ff: dict, z_stick) -> dict:
    """The truncation error of the wall v rows on an x ladder (dz fixed) split into its parts.

    c, f, ff: levels dx, dx/2, dx/4 (same dz). tau = F_c(R u_f) on the wall rows; the parts:
    * z faces: the half-cell faces [0, dx/2] carry the wall node's flux (dx/2) F_z(x = 0),
      against the Simpson integral of F_z over [0, dx/2] from the dx/4 level;
    * x face: (P / gbar)(v_0 - v_1) dz / dx at x = dx/2 against -(P / g) v_x dz there from the
      dx/4 level (4th-order central v_x);
    * the remainder (gravity and the wall traction are exact; the rest is the fine level's own
      error). Each part is weighted with lambda of the wall row (the DWR share)."""
    vr, gr = restrict(f["_v"], 2, 1), restrict(f["_g"], 2, 1, log=True)
    _, grid, lam, tau = dwr(c, vr, gr)
    lam, tau = lam[:, 0, V], tau[:, 0, V]
    sc = c["_scene"]
    pc = sc.material.phi * math.cos(sc.theta)
    dx, dz, z, nz = grid.dx, grid.dz, grid.z, grid.nz
    v4, g4 = ff["_v"], ff["_g"]
    Pf = pc * np.arange(1, nz) * dz

    def Fz(v, g, i):
        return Pf / (0.5 * (g[:-1, i] + g[1:, i])) * (v[:-1, i] - v[1:, i]) / dz

    ez = (0.5 * dx * Fz(vr, gr, 0)
          - (Fz(v4, g4, 0) + 4 * Fz(v4, g4, 1) + Fz(v4, g4, 2)) / 6 * 0.5 * dx)
    tau_z = np.zeros(nz)
    tau_z[:-1] += ez
    tau_z[1:] -= ez
    Pn = pc * z
    q = dx / 4
    vx = (v4[:, 0] - 8 * v4[:, 1] + 8 * v4[:, 3] - v4[:, 4]) / (12 * q)
    tau_x = (Pn / (0.5 * (gr[:, 0] + gr[:, 1])) * (vr[:, 0] - vr[:, 1]) * dz / dx
             + Pn / g4[:, 2] * vx * dz)
    slip = tau != 0.0                # stick rows are min(c ell, R) = 0 at ell = 0
    parts = {"total": -lam * tau, "z faces": -lam * tau_z, "x face": -lam * tau_x}
    parts["remainder"] = parts["total"] - parts["z faces"] - parts["x face"]
    zs = z_stick if z_stick is not None else grid.H
    bands = {"all": np.ones(nz, bool), "z<1": z < 1, "1<=z<5": (z >= 1) & (z < 5),
             "z>=5": z >= 5}
    return {"h": c["spacing"], "dwr_wall_v_rows": {
        b: {k: float(np.sum(np.where(slip & m & (z < zs + 1), v, 0.0))) for k, v in parts.items()}
        for b, m in bands.items()}}


def run_experiments(paper_levels: dict, z_stick) -> tuple[dict, str]:
    from ngfpetsc import fluidity, momentum
    out, md = {}, []
    # E0: the wall-row term split on the baseline x ladder
    ok = [lv for lv in paper_levels["x"] if lv.get("converged")]
    split = [wall_row_split(a, b, c, z_stick) for a, b, c in zip(ok, ok[1:], ok[2:])
             if a["_scene"].geometry.W / a["spacing"][0] % 2 == 0]
    out["wall_row_split"] = split
    if split:
        bands = list(split[0]["dwr_wall_v_rows"].keys())
        parts = ["total", "z faces", "x face", "remainder"]
        cols = ["dx -> dx/2"] + [f"{b}: {k}" for b in bands for k in parts]
        md.append("#### E0 (diagnostic): the wall v rows' share of the x-ladder solution part, by "
                  "term (dz = 0.5; order in brackets)\n\n| " + " | ".join(cols) + " |\n|"
                  + "---|" * len(cols) + "\n")
        for k, r in enumerate(split):
            cells = [f"{r['h'][0]} -> {r['h'][0] / 2}"]
            for b in bands:
                for t in parts:
                    val = r["dwr_wall_v_rows"][b][t]
                    prev = split[k - 1]["dwr_wall_v_rows"][b][t] if k else None
                    cells.append(f"{val:+.2e}{_p(order(prev, val) if prev is not None else None)}")
            md.append("| " + " | ".join(cells) + " |\n")
        md.append("\n")
    # E1, E2: patched terms, each ladder against the unpatched scheme
    def ladder_rows(ov, ladder, hs, tag):
        rows = []
        for h in hs:
            r = solve_level(ov, spacing_of(ladder, h))
            rows.append({k: v for k, v in r.items() if not k.startswith("_")})
            print(f"[{tag} {ladder}] {r['spacing']}: {'ok' if r['converged'] else r['reason']} "
                  f"Q* = {r.get('Q_star')}", flush=True)
            if not r["converged"]:
                break
        return rows

    fric = VARIANTS["frictionless"][0]
    strip_ = lambda rows: [{k: v for k, v in lv.items() if not k.startswith("_")}  # noqa: E731
                           for lv in rows]
    base = {("frictionless", "z"): None, ("paper", "z"): strip_(paper_levels["z"]),
            ("paper", "iso"): [{k: v for k, v in lv.items() if not k.startswith("_")}
                               for lv in paper_levels["iso"]],
            ("paper", "x"): [{k: v for k, v in lv.items() if not k.startswith("_")}
                             for lv in paper_levels["x"]]}
    cases = [
        ("E1", "nodal sqrt(P) in the fluidity source S(mu, P)", fluidity,
         "local_relaxation", local_relaxation_nodal(fluidity.local_relaxation),
         [("frictionless", fric, "z", H_1D + [0.015625]),
          ("paper", {}, "iso", H_ISO + [0.03125]),
          ("paper", {}, "z", H_1D)]),
        ("E2", "quadratic face fluidity at the wall x face", momentum, "shear_flux",
         shear_flux_wall_face_g, [("paper", {}, "x", H_1D)]),
    ]
    for tag, title, module, name, func, ladders in cases:
        md.append(f"#### {tag}: {title} (EXPERIMENT, monkeypatched `{module.__name__}.{name}`)\n\n"
                  "D = Q*(scheme) - Q*(experiment) at the same spacing, p_D its order from "
                  "successive levels; p_Q the experiment's own successive-difference order.\n\n"
                  "| variant | ladder | spacing | Q* scheme | Q* experiment | D | p_D | "
                  "dQ experiment | p_Q experiment | v_max experiment |\n"
                  "|---|---|---|---|---|---|---|---|---|---|\n")
        res = []
        for var, ov, ladder, hs in ladders:
            ref = base.get((var, ladder))
            if ref is None:
                ref = ladder_rows(ov, ladder, hs, f"{tag} baseline {var}")
            with patched(module, name, func):
                rows = ladder_rows(ov, ladder, hs, f"{tag} {var}")
            qref = {json.dumps(r["spacing"]): r.get("Q_star") for r in ref if r.get("converged")}
            prev_d = prev_q = prev_dq = None
            for r in rows:
                q = r.get("Q_star") if r["converged"] else None
                qb = qref.get(json.dumps(r["spacing"]))
                r["Q_scheme"] = qb
                r["D"] = qb - q if (q is not None and qb is not None) else None
                r["p_D"] = order(prev_d, r["D"]) if prev_d is not None else None
                r["dQ"] = prev_q - q if (prev_q is not None and q is not None) else None
                r["p_Q"] = order(prev_dq, r["dQ"]) if prev_dq is not None else None
                prev_d, prev_q, prev_dq = r["D"], q, r["dQ"]
                md.append(f"| {var} | {ladder} | {json.dumps(r['spacing'])} | {f3(qb, '.9f')} | "
                          f"{f3(q, '.9f')} | {f3(r['D'], '+.3e')} | {f3(r['p_D'], '.2f')} | "
                          f"{f3(r['dQ'], '+.3e')} | {f3(r['p_Q'], '.2f')} | "
                          f"{f3(r.get('v_max'), '.7f')} |\n")
            res.append({"variant": var, "ladder": ladder, "levels": rows})
        out[tag] = {"title": title, "results": res}
        md.append("\n")
    return out, "".join(md)


# --------------------------------------------------------------------------------------------
# report
# --------------------------------------------------------------------------------------------
def f3(x, fmt=".3g"):
    if x is None:
        return ""
    if isinstance(x, float):
        return format(x, fmt)
    return str(x)


def md_ladder(name: str, ladder: str, levels: list[dict], pairs: list[dict]) -> str:
    pts = list(levels[0].get("points", {}).keys())
    cols = ["spacing", "conv", "solve_s", "stick from z", "Q*", "dQ", "p_Q", "v_max", "dv_max",
            "p_v_max", "max|dv|", "at (x,z)", "p_max|dv|"] + [f"p {k}" for k in pts]
    out = (f"#### {name}, ladder `{ladder}`\n\n| " + " | ".join(cols) + " |\n|"
           + "---|" * len(cols) + "\n")
    for k, lv in enumerate(levels):
        pr = pairs[k - 1] if 0 < k <= len(pairs) else None
        cells = [json.dumps(lv["spacing"]), "yes" if lv["converged"] else lv["reason"],
                 f3(lv["solve_s"]), f3(lv.get("stick_from_depth")),
                 f3(lv.get("Q_star"), ".9f"), f3(pr and pr["dQ"], "+.3e"),
                 f3(pr and pr.get("p_Q"), ".2f"),
                 f3(lv.get("v_max"), ".7f"), f3(pr and pr["dv_max"], "+.2e"),
                 f3(pr and pr.get("p_v_max"), ".2f"),
                 f3(pr and pr["max_dv"], ".2e"), json.dumps(pr["max_dv_at"]) if pr else "",
                 f3(pr and pr.get("p_max_dv"), ".2f")]
        cells += [f3(pr["p_points"].get(p), ".2f") if pr and "p_points" in pr else "" for p in pts]
        out += "| " + " | ".join(cells) + " |\n"
    return out + "\n"


def md_regions(name: str, ladder: str, pairs: list[dict]) -> str:
    if not pairs:
        return ""
    keys = list(pairs[0]["dQ_regions"].keys())
    cols = ["h -> h/2", "dQ", "positive part", "negative part", "solution part",
            "quadrature part"] + keys
    out = (f"#### {name}, ladder `{ladder}`: where Q*_h - Q*_h/2 comes from "
           "(exact partition over coarse cells; order in brackets)\n\n| " + " | ".join(cols)
           + " |\n|" + "---|" * len(cols) + "\n")
    for pr in pairs:
        cells = [f"{pr['h']} -> {pr['h_fine']}", f3(pr["dQ"], "+.2e") + _p(pr.get("p_Q")),
                 f3(pr["dQ_pos"], "+.2e"), f3(pr["dQ_neg"], "+.2e"),
                 f3(pr["dQ_solution"], "+.2e") + _p(pr.get("p_solution")),
                 f3(pr["dQ_quadrature"], "+.2e") + _p(pr.get("p_quadrature"))]
        cells += [f3(pr["dQ_regions"][k], "+.2e") + _p(pr.get("p_regions", {}).get(k))
                  for k in keys]
        out += "| " + " | ".join(cells) + " |\n"
    return out + "\n"


def md_dwr(name: str, ladder: str, pairs: list[dict]) -> str:
    pairs = [p for p in pairs if "dwr" in p]
    if not pairs:
        return ""
    keys = list(pairs[0]["dwr"].keys())
    cols = ["h -> h/2", "solution part", "dwr_check"] + [f"{k}: v / g rows" for k in keys]
    out = (f"#### {name}, ladder `{ladder}`: sources of the solution part "
           "(dual-weighted truncation error -lambda tau by region and equation; order in brackets)"
           "\n\n| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n")
    for pr in pairs:
        pd = pr.get("p_dwr", {})
        cells = [f"{pr['h']} -> {pr['h_fine']}", f3(pr["dQ_solution"], "+.2e"),
                 f3(pr["dwr_check"], "+.2e")]
        for k in keys:
            v, g = pr["dwr"][k]["v rows"], pr["dwr"][k]["g rows"]
            cells.append(f"{v:+.2e}{_p(pd.get(k, {}).get('v rows'))} / "
                         f"{g:+.2e}{_p(pd.get(k, {}).get('g rows'))}")
        out += "| " + " | ".join(cells) + " |\n"
    return out + "\n"


def _p(x):
    return "" if x is None else f" ({x:.2f})"


def additivity(levels: dict) -> tuple[list[dict], str]:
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
    if len(rows) < 2:
        return rows, ""
    cols = ["h -> h/2", "dQ iso", "p iso", "dQ x (dz = 0.5)", "p x", "dQ z (dx = 0.5)", "p z",
            "dQ x + dQ z", "p (x + z)", "d mixed", "|dQ x| / |dQ iso|"]
    out = ("| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n")
    for a, b in zip(rows, rows[1:]):
        s = b["dQ_x"] + b["dQ_z"]
        out += "| " + " | ".join([f"{a['h']} -> {b['h']}", f"{b['dQ_iso']:+.3e}",
                                  f3(b.get("p_iso"), ".2f"),
                                  f"{b['dQ_x']:+.3e}", f3(b.get("p_x"), ".2f"), f"{b['dQ_z']:+.3e}",
                                  f3(b.get("p_z"), ".2f"), f"{s:+.3e}",
                                  f3(b.get("p_x_plus_z"), ".2f"),
                                  f"{b['d_mixed']:+.2e}",
                                  f"{abs(b['dQ_x'] / b['dQ_iso']):.2f}"]) + " |\n"
    return rows, out


def strip(obj):
    if isinstance(obj, dict):
        return {k: strip(v) for k, v in obj.items() if not k.startswith("_")}
    if isinstance(obj, list):
        return [strip(v) for v in obj]
    return obj


def write_atomic(path: Path, text: str):
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-finest", action="store_true",
                    help="leave 0.015625 d out of the paper scene's iso ladder (130 s, 5.5 GB)")
    ap.add_argument("--quick", action="store_true", help="paper scene and frictionless column only")
    ap.add_argument("--no-experiments", action="store_true", help="skip the experiments E0-E2")
    ap.add_argument("--out", default=str(ROOT / "runs" / "accuracy" / "results"))
    a = ap.parse_args()
    out_dir = Path(a.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    variants = dict(VARIANTS)
    if not a.no_finest:
        ov, lad, desc = variants["paper"]
        variants["paper"] = (ov, dict(lad, iso=lad["iso"] + [0.015625]), desc)
    if a.quick:
        variants = {k: variants[k] for k in ("paper", "frictionless")}
    results = {}
    md = ["# Observed order of the grid error, W = 19 (issue 13, item 2)\n",
          "The scheme: sqrt(P) of the local source as its exact control-volume mean "
          "(`solver.source_sqrt_P = \"cell_mean\"`, the default). Experiment E1 below takes it "
          "at the node, the earlier scheme, whose whole study is `order_study_node_sqrtP.md`.\n",
          f"`python runs/accuracy/order_study.py{' --no-finest' if a.no_finest else ''}"
          f"{' --quick' if a.quick else ''}`; pointwise_rtol {RTOL:g}, one rank. "
          "p = log2(|d_h| / |d_h/2|) from successive differences d_h = q_h - q_h/2. Ladders: "
          "`iso` dx = dz = h; `x` dx = h, dz = 0.5; `z` dz = h, dx = 0.5.\n"]
    for name, (ov, ladders, desc) in variants.items():
        t_var = time.perf_counter()
        levels, pairs_all = {}, {}
        for ladder, hs in ladders.items():
            levels[ladder] = []
            for h in hs:
                sp = spacing_of(ladder, h)
                r = solve_level(ov, sp)
                levels[ladder].append(r)
                print(f"[{name} {ladder}] {sp}: {'ok' if r['converged'] else r['reason']} "
                      f"{r['solve_s']:.1f} s Q* = {r.get('Q_star')}", flush=True)
                if not r["converged"]:
                    break
        # the stick-slip depth of the finest converged level of any ladder
        z_stick = None
        finest = [lv for lad in levels.values() for lv in lad if lv.get("converged")]
        if finest:
            best = min(finest, key=lambda lv: lv["spacing"][0] * lv["spacing"][1])
            z_stick = best.get("stick_from_depth")
        for ladder, lvs in levels.items():
            ok = [lv for lv in lvs if lv.get("converged")]
            pairs = [compare(c, f, z_stick, with_dwr=min(c["spacing"]) >= DWR_MIN_H
                             and min(f["spacing"]) >= DWR_MIN_H / 2)
                     for c, f in zip(ok, ok[1:])]
            add_orders(pairs)
            pairs_all[ladder] = pairs
        add_rows, add_md = additivity(levels)
        results[name] = {"description": desc, "overrides": ov, "z_stick": z_stick,
                         "levels": strip(levels), "pairs": strip(pairs_all),
                         "additivity": add_rows, "time_s": round(time.perf_counter() - t_var, 1)}
        md.append(f"## {name}: {desc}\n")
        for ladder in levels:
            md.append(md_ladder(name, ladder, levels[ladder], pairs_all[ladder]))
        if add_md:
            md.append(f"#### {name}: the iso differences as the sum of the x and z parts\n\n"
                      "E_x(h) = Q(h, 0.5) - Q(0.5, 0.5), E_z(h) = Q(0.5, h) - Q(0.5, 0.5), "
                      "mixed = Q(h, h) - Q(h, 0.5) - Q(0.5, h) + Q(0.5, 0.5).\n\n" + add_md + "\n")
        for ladder in levels:
            md.append(md_regions(name, ladder, pairs_all[ladder]))
            md.append(md_dwr(name, ladder, pairs_all[ladder]))
        if name == "paper" and not a.no_experiments:
            t_exp = time.perf_counter()
            exp_res, exp_md = run_experiments(levels, z_stick)
            results["experiments"] = {"results": strip(exp_res),
                                      "time_s": round(time.perf_counter() - t_exp, 1)}
            md.append("## Experiments (paper scene)\n\n" + exp_md)
        print(f"[{name}] {results[name]['time_s']} s", flush=True)
        for lvs in levels.values():        # drop the fields before the next variant
            for lv in lvs:
                for k in [k for k in lv if k.startswith("_")]:
                    del lv[k]
        gc.collect()
    total = time.perf_counter() - t_start
    md.append(f"\nTotal run time {total:.0f} s.\n")
    text = "\n".join(md)
    write_atomic(out_dir / "order_study.json",
                 json.dumps({"rtol": RTOL, "total_s": round(total, 1), "variants": results},
                            indent=1, default=float) + "\n")
    write_atomic(out_dir / "order_study.md", text)
    print(text)
    print(f"done in {total:.0f} s -> {out_dir.name}/order_study.md")


if __name__ == "__main__":
    main()
