"""The experiments of the order study on the paper scene, each a change of one part of the
scheme measured against the scheme itself (``python runs/accuracy/order_study.py``):

* E0: the wall v rows' DWR share of the x ladder split into the half-cell's z faces, its x face
  and the rest (``wall_row_split``);
* E1: sqrt(P) in the fluidity source S(mu, P) at the node (``solver.source_sqrt_P = "node"``,
  the midpoint rule) instead of the scheme's exact control-volume mean; D = Q*(scheme) -
  Q*(E1) isolates the midpoint rule's error at the free surface;
* E2: a quadratic face fluidity on the wall x faces (``quadratic_wall_face_g``, the
  ``face_fluidity`` of ``momentum.shear_flux``; the term given to the solve in place of the
  scheme's through ``HeapFlowProblem``'s ``replace_terms``).
"""
from __future__ import annotations

import json
import math
from functools import partial

import numpy as np

from ngfpetsc.grid import V
from ngfpetsc.momentum import shear_flux

from order_analysis import dwr, order, restrict
from order_report import md_e0, md_experiment_header, md_experiment_row
from order_solves import H_1D, H_ISO, VARIANTS, solve_ladder, strip


def quadratic_wall_face_g(p, f):
    """EXPERIMENT: the face fluidity of ``momentum.shear_flux`` (its ``face_fluidity``) with
    the x face next to each wall taken from the quadratic through the wall node and the next
    two, (3 g_0 + 6 g_1 - g_2) / 8, instead of the mean (g_0 + g_1) / 2 (the near-wall
    fluidity layer has |g_xx| up to 0.7); the mean where the quadratic falls below a quarter
    of the smaller node value."""
    ga, gb = p.g[f.a], p.g[f.b]
    gbar = 0.5 * (ga + gb)
    ia, ib = p.i[f.a], p.i[f.b]
    xface = (f.b - f.a) == 1
    left, right = xface & (ia == 0), xface & (ib == p.grid.nx)
    wall_face = left | right
    third = np.where(left, f.b + 1, np.where(right, f.a - 1, f.a))   # (f.a: weight 0)
    w_a, w_b = np.where(left, 3 / 8, 6 / 8), np.where(left, 6 / 8, 3 / 8)
    gq = np.where(wall_face, w_a * ga + w_b * gb - p.g[third] / 8, gbar)
    use = wall_face & (gq > 0.25 * np.minimum(ga, gb))
    weights = ((f.a, np.where(use, w_a, 0.5)), (f.b, np.where(use, w_b, 0.5)),
               (third, np.where(use, -1 / 8, 0.0)))
    return np.where(use, gq, gbar), weights


shear_flux_wall_face_g = partial(shear_flux, face_fluidity=quadratic_wall_face_g)
"""Experiment E2's flux term, given to the solve in place of ``shear_flux``."""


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


def e0_wall_rows(paper_levels: dict, z_stick) -> tuple[list, str]:
    """E0 on the paper scene's x ladder: every three successive levels whose coarse one has
    an even number of cells across."""
    ok = [lv for lv in paper_levels["x"] if lv.get("converged")]
    split = [wall_row_split(a, b, c, z_stick) for a, b, c in zip(ok, ok[1:], ok[2:])
             if a["_scene"].geometry.W / a["spacing"][0] % 2 == 0]
    return split, md_e0(split)


def ladder_rows(ov: dict, ladder: str, hs: list, tag: str, replace_terms=None) -> list[dict]:
    """The levels of one ladder without their fields, up to the first that fails."""
    return strip(solve_ladder(ov, ladder, hs, tag, replace_terms))


NODE_SQRT_P = {"solver.source_sqrt_P": "node"}
ONE_SIDED = {"solver.wall_stress_ratio": "one_sided"}


def experiment_cases() -> list[tuple]:
    """(tag, title, what is changed, scene overrides, replaced terms, ladders); a ladder is
    (variant, its overrides, ladder, spacings)."""
    fric = VARIANTS["frictionless"][0]
    return [
        ("E1", "nodal sqrt(P) in the fluidity source S(mu, P)", "`solver.source_sqrt_P = node`",
         NODE_SQRT_P, None,
         [("frictionless", fric, "z", H_1D + [0.015625]),
          ("paper", {}, "iso", H_ISO + [0.03125]),
          ("paper", {}, "z", H_1D)]),
        ("E2", "quadratic face fluidity at the wall x face",
         "`shear_flux` replaced by `shear_flux_wall_face_g`", {},
         {"shear_flux": shear_flux_wall_face_g}, [("paper", {}, "x", H_1D)]),
        ("E3", "the one-sided difference for mu_x at every wall node (the scheme before the "
         "wall's traction ratio)", "`solver.wall_stress_ratio = one_sided`", ONE_SIDED, None,
         [("paper", {}, "iso", H_ISO + [0.03125]),
          ("paper", {}, "x", H_1D)]),
    ]


def with_differences(rows: list[dict], qref: dict) -> list[dict]:
    """Each experiment level with the scheme's Q* at its spacing, D = Q*(scheme) - Q*(it), and
    the orders of D and of its own successive differences."""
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
    return rows


def run_experiments(paper_levels: dict, z_stick) -> tuple[dict, str]:
    """E0 to E3 (module docstring); the scheme's own levels of the paper scene are
    ``paper_levels``. Returns (results, markdown)."""
    split, md0 = e0_wall_rows(paper_levels, z_stick)
    out, md = {"wall_row_split": split}, [md0]
    base = {("paper", ladder): strip(paper_levels[ladder]) for ladder in ("z", "iso", "x")}
    for tag, title, change, extra, terms, ladders in experiment_cases():
        md.append(md_experiment_header(tag, title, change))
        res = []
        for var, ov, ladder, hs in ladders:
            ref = base.get((var, ladder))
            if ref is None:
                ref = ladder_rows(ov, ladder, hs, f"{tag} baseline {var}")
            rows = ladder_rows({**ov, **extra}, ladder, hs, f"{tag} {var}", terms)
            qref = {json.dumps(r["spacing"]): r.get("Q_star") for r in ref if r.get("converged")}
            md += [md_experiment_row(var, ladder, r) for r in with_differences(rows, qref)]
            res.append({"variant": var, "ladder": ladder, "levels": rows})
        out[tag] = {"title": title, "results": res}
        md.append("\n")
    return out, "".join(md)
