"""Regenerate the paper's figures (Liu & Henann) into docs/figures/: solve, cache, plot.

    python runs/paper/figures.py [--only fig2,fig3,fig4,fig5] [--quick] [--replot]

Solving and plotting are separate. The compute part of each figure group (fig2; fig3; fig4 and
fig5, which share their sweeps) stores everything its plots need (fields as float32, profiles,
scalars, wall stick/slip) in ``runs/paper/results/figures_cache/<group>.npz`` (not committed);
``--replot`` redraws the figures and rewrites ``docs/figures/figures.json`` from those caches
without solving (the ``timing_s`` record of the last computing run is kept). ``--only`` picks
groups in either mode; ``--quick`` computes on coarser grids (below).

What each figure shows (depth z below the free surface points down in every field and
v_wall panel; the stick/slip boundary is where the grains stop slipping on the side wall,
``ngfpetsc.quantities.wall_state``):

* ``fig2.png``: W = 19, H = 20, 0.125 d (``--quick``: 0.25 d), theta = 26.1 and 28.0 deg
  (``runs/paper/fig2_theta*.toml``). (a), (b) linear contours of v of the steady NGF form, with
  dashed isolines v = 10^-k for the creeping bulk and the wall's sticking part as a thick bar;
  (c) v_wall(z) = v(x = 1 d, z) linear and (d) semi-log for the steady form (solid), the dynamic
  form (dotted; TS to 1000 t_0) and the local rheology (dashed; A = 0, ``local_eps`` = 1e-4, the
  grid twice as coarse if the paper grid fails, said in the label), each angle one colour and
  marker; open diamonds mark the stick/slip boundary. The local curve stops before it falls
  below FLOOR_CUT = 5 times the creep floor of the regularised wall law (slip velocity
  100 eps^2 = 1e-6, the grey line), where it bends into that floor. ``fig2_theta26.1.png`` and
  ``fig2_theta28.0.png`` show one angle each (field, linear, semi-log).
* ``fig3.png``: W = 142, H = 140, 0.5 d (``--quick``: 1 d), Q* = 4.4, 15, 40 and 91 with theta
  found by flow-rate control (``runs/paper/fig3_w142_Q*.toml``): (a), (b) linear v for 4.4 and
  91 (dashed isolines and stick bars as in fig2); (c) v_wall(z) linear over the flowing layer
  (down to the deepest stick/slip boundary), (d) semi-log over the whole depth; (e) v_surf(x).
* ``fig4.png``: (a) tan(theta) and (b) v'_max against Q' for the NGF model, W = 19 (0.25 d, H = 20,
  22 to 30 deg) and W = 142 (1 d, H = 140, 21.75 to 26 deg; warm-started sweeps), the four 0.5 d
  flow-rate-controlled runs of fig3 as markers, and the local rheology for W = 19 (0.5 d) and
  W = 142 (the same 38 cells across the width, 3.7 d), whose collapse is exact up to the grid.
  The largest differences between the curves of the two widths go to figures.json
  (``fig4_collapse``, ``fig4_collapse_local``).
* ``fig5.png``: (a) h/d and lambda/d against Q' for W = 19 (the fig4 sweep, and lambda again with
  H = 60, where the floor is far from the fit window); (b) lambda/d against W/d for W = 12, 19, 38,
  71, 142 at 1 d, 24 deg, H = max(60, W), with the least-squares power law and the W^(1/4) law
  with its least-squares prefactor, open markers for the 10 d and 20 d fit windows; (c) the
  centre-line tails ln v_center against z - z_top with the default 5 d fit window shaded and the
  fitted lines; (d) the local decay length -1 / (d ln v_center / dz) over the same depths, the
  fitted lambda as a black bar over the window.

``--quick`` uses the coarser grids above and fewer W = 142 and local-rheology angles. Progress and
the total time are printed; the numbers behind every figure go to ``docs/figures/figures.json``:
per run the scalars and ``wall`` (stick/slip split of the left wall, ``boundary_depth`` the
midpoint between the deepest slipping and the shallowest sticking node; ``symmetric``: the right
wall agrees), the sweeps (``sweep_*``, with ``wall`` per angle), the collapse measures, the
lambda(W) fits (``lambda_vs_W``: free exponent, ``quarter_power_fit`` with the exponent fixed
at 1/4, the fit windows) and ``figure_modes`` (quick or full, per group).
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
FIG = ROOT / "docs" / "figures"
CACHE = ROOT / "runs" / "paper" / "results" / "figures_cache"
sys.path.insert(0, str(ROOT))

GROUPS = {"fig2": ("fig2",), "fig3": ("fig3",), "fig45": ("fig4", "fig5")}
TIMING_NAMES = {"fig2": "fig2", "fig3": "fig3", "fig45": "fig4,fig5"}


# =============================================================================================
# Cache: a tree of dicts/lists whose numpy arrays go into one npz, the rest into JSON beside them
# =============================================================================================
def _pack(tree, arrays: dict):
    if isinstance(tree, np.ndarray):
        key = f"a{len(arrays)}"
        arrays[key] = tree
        return {"__array__": key}
    if isinstance(tree, dict):
        return {k: _pack(v, arrays) for k, v in tree.items()}
    if isinstance(tree, (list, tuple)):
        return [_pack(v, arrays) for v in tree]
    return tree.item() if isinstance(tree, np.generic) else tree


def _unpack(tree, arrays):
    if isinstance(tree, dict):
        if set(tree) == {"__array__"}:
            return arrays[tree["__array__"]]
        return {k: _unpack(v, arrays) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_unpack(v, arrays) for v in tree]
    return tree


def save_cache(group: str, tree: dict):
    from ngfpetsc.output import atomic_path
    CACHE.mkdir(parents=True, exist_ok=True)
    arrays: dict = {}
    meta = json.dumps(_pack(tree, arrays))
    with atomic_path(CACHE / f"{group}.npz") as tmp:
        np.savez_compressed(tmp, _meta=np.array(meta), **arrays)


def load_cache(group: str) -> dict | None:
    path = CACHE / f"{group}.npz"
    if not path.exists():
        return None
    with np.load(path, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files if k != "_meta"}
        return _unpack(json.loads(str(f["_meta"][()])), arrays)


# =============================================================================================
# Compute: solves and what the plots need from them
# =============================================================================================
def solve_scene(scene, X0=None):
    from ngfpetsc.output import collect
    from ngfpetsc.solver import solve
    sol = solve(scene, X0=X0, verbose=False)
    if not sol.converged:
        raise RuntimeError(f"{scene.name}: {sol.reason}")
    return sol, collect(sol)


def run_entry(sol, d: dict, kind: str) -> dict:
    """What the cache keeps of one solve: grid, v (float32), profiles, scalars, walls."""
    delta = sol.problem.wall_slip_delta if sol.problem is not None else 0.0
    return {"kind": kind, "spacing": [sol.grid.dx, sol.grid.dz], "W": sol.grid.W, "H": sol.grid.H,
            "x": np.asarray(d["x"], float), "z": np.asarray(d["z"], float),
            "v": np.asarray(d["v"], np.float32),
            "profiles": {k: np.asarray(v, float) for k, v in d["profiles"].items()},
            "scalars": dict(d["scalars"]), "walls": d["walls"], "wall_slip_delta": float(delta)}


def fig2_case(base, kind: str, sets: dict, label: str, angle: str, sp: float):
    """One fig2 solve; the local rheology falls back to twice the spacing. (label, entry) or
    None if nothing converged."""
    t0 = time.perf_counter()
    try:
        sol, d = solve_scene(base.replace(**sets) if sets else base)
    except RuntimeError as exc:             # plot what converged, say what did not
        if kind != "local":
            print(f"  fig2 theta = {angle}: {label}: not converged ({exc}); left out", flush=True)
            return None
        print(f"  fig2 theta = {angle}: {label}: not converged ({exc}); trying {2 * sp:g} d",
              flush=True)
        label += f", {2 * sp:g} d"
        try:
            sol, d = solve_scene(base.replace(**dict(sets, **{"geometry.spacing": 2 * sp})))
        except RuntimeError as exc2:
            print(f"  fig2 theta = {angle}: {label}: not converged ({exc2}); left out", flush=True)
            return None
    entry = run_entry(sol, d, kind)
    entry["scalars"]["wall_time_s"] = round(time.perf_counter() - t0, 2)
    entry["scalars"]["newton_total"] = int(sol.snes_its_total)
    print(f"  fig2 theta = {angle}: {label}: Q* = {entry['scalars']['Q_star']:.5g} "
          f"({time.perf_counter() - t0:.1f} s)", flush=True)
    return label, entry


def compute_fig2(quick: bool) -> dict:
    from ngfpetsc.scene import load_scene
    sp = 0.25 if quick else 0.125
    angles = {}
    for angle in ("26.1", "28.0"):
        base = load_scene(ROOT / "runs" / "paper" / f"fig2_theta{angle}.toml",
                          [f"geometry.spacing={sp}"])
        local = {"effects.rheology": "local", "material.A": None}
        runs = {}
        for kind, label, sets in (
                ("steady", "steady NGF", {}),
                ("dynamic", "dynamic NGF (1000 t_0)", {"effects.form": "dynamic"}),
                ("local", f"local rheology (eps = {base.effects.local_eps:g})", local)):
            got = fig2_case(base, kind, sets, label, angle, sp)
            if got:
                runs[got[0]] = got[1]
        angles[angle] = {"runs": runs, "local_eps": base.effects.local_eps}
    return {"spacing": sp, "angles": angles}


FIG3_TARGETS = ("4.4", "15", "40", "91")


def compute_fig3(quick: bool) -> dict:
    from ngfpetsc.flow_control import solve_flow_rate
    from ngfpetsc.output import collect
    from ngfpetsc.scene import load_scene
    sp = 1.0 if quick else 0.5
    runs = {}
    for q in FIG3_TARGETS:
        sc = load_scene(ROOT / "runs" / "paper" / f"fig3_w142_Q{q}.toml", [f"geometry.spacing={sp}"])
        t0 = time.perf_counter()
        try:
            sol = solve_flow_rate(sc, verbose=True)
            if not sol.converged:
                raise RuntimeError(sol.reason)
        except Exception as exc:       # NoFlowError or a failed solve: plot the others
            print(f"  fig3 Q* = {q}: not reached ({exc}); left out", flush=True)
            continue
        entry = run_entry(sol, collect(sol), "steady")
        entry["scalars"]["control"] = {k: sol.control[k] for k in
                                       ("theta_deg", "iterations", "solves_on_scene_grid")}
        entry["scalars"]["wall_time_s"] = time.perf_counter() - t0
        runs[q] = entry
        print(f"  fig3 Q* = {q}: theta = {sol.control['theta_deg']:.4f} deg, "
              f"Q* = {entry['scalars']['Q_star']:.6g}, {sol.control['iterations']} solves "
              f"({sol.control['solves_on_scene_grid']} on {sp:g} d), "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    return {"spacing": sp, "runs": runs}


LAMBDA_WINDOWS = (5.0, 10.0, 20.0)


def floor_margin_depth(H: float) -> float:
    """Deepest z of a lambda fit (ngfpetsc.quantities.default_window): the floor bends the tail."""
    return H - max(3.0, 0.1 * H)


def lambda_by_window(d: dict, H: float) -> dict:
    """lambda fitted over [z_top, z_top + L] (L of LAMBDA_WINDOWS, floor margin kept), with
    z_top the top of the creeping zone (the start of the default window): how much the decay
    length depends on the window, i.e. how far the tail is from exponential."""
    lo = (d["scalars"].get("lambda_window") or [None])[0]
    if lo is None:
        return {}
    z, vc = d["profiles"]["z"], d["profiles"]["v_center"]
    floor = floor_margin_depth(H)
    out = {}
    for L in LAMBDA_WINDOWS:
        sel = (z >= lo) & (z <= min(lo + L, floor)) & (vc > 0)
        if sel.sum() >= 3 and lo + L <= floor:
            out[f"{L:g}"] = float(-1.0 / np.polyfit(z[sel], np.log(vc[sel]), 1)[0])
    return out


def sweep_scene(W: float, H: float, spacing, theta: float, local: bool):
    from ngfpetsc.scene import scene_from_dict
    raw = {"geometry": {"W": W, "H": H, "spacing": spacing}, "control": {"theta_deg": theta}}
    if local:
        raw["effects"] = {"rheology": "local"}      # A unset: the local law's A = 0
    return scene_from_dict(raw)


SWEEP_KEYS = ("Q_star", "Q_prime", "v_max", "v_max_prime", "h_flow", "lambda")


def theta_sweep(W: float, spacing, thetas, H: float = 20.0, local: bool = False,
                profiles: bool = False):
    """One row per angle (scalars, lambda by window, wall stick/slip; with ``profiles`` also
    z, v_center and the lambda window). NGF sweeps are warm-started from the previous angle
    and must converge; the local rheology starts cold (warm starts failed there) and an angle
    that does not converge is left out."""
    rows, X = [], None
    what = f"sweep W = {W:g}" + (" (local)" if local else "")
    for th in thetas:
        t0 = time.perf_counter()
        try:
            sol, d = solve_scene(sweep_scene(W, H, spacing, th, local), X0=X)
        except RuntimeError as exc:
            if not local:
                raise
            print(f"  {what}: theta = {th}: not converged ({exc}); left out", flush=True)
            continue
        X = None if local else sol.X
        s = d["scalars"]
        row = {"theta_deg": th, **{k: s[k] for k in SWEEP_KEYS},
               "lambda_by_window": lambda_by_window(d, H), "wall": wall_record(d["walls"])}
        if profiles:
            row.update(lambda_window=s["lambda_window"], H=H,
                       z=np.asarray(d["profiles"]["z"], float),
                       v_center=np.asarray(d["profiles"]["v_center"], float))
        rows.append(row)
        print(f"  {what}: theta = {th} -> Q* = {s['Q_star']:.4g}, lambda = {s['lambda']} "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
    return rows


W19_THETAS = [30.0, 29.0, 28.0, 27.0, 26.0, 25.0, 24.0, 23.0, 22.5, 22.0]
W142_THETAS = [26.0, 25.0, 24.0, 23.5, 23.0, 22.5, 22.0, 21.75]
LOCAL_THETAS = [30.0, 28.0, 26.0, 24.0, 23.0, 22.0]
LOCAL_CELLS = 38            # cells across the width of both local-rheology curves (W = 19: 0.5 d)
LAMBDA_WIDTHS = [12.0, 19.0, 38.0, 71.0, 142.0]


def local_spacing(W: float, H: float) -> list[float]:
    """[dx, dz] with LOCAL_CELLS cells across W and square-ish cells that divide H."""
    dx = W / LOCAL_CELLS
    return [dx, H / round(H / dx)]


def compute_fig45(quick: bool) -> dict:
    rows = theta_sweep(19.0, 0.25, W19_THETAS)
    deep = theta_sweep(19.0, 0.5, W19_THETAS, H=60.0)       # lambda away from the floor
    wide = theta_sweep(142.0, 1.0, W142_THETAS[::3] if quick else W142_THETAS, H=140.0)
    thetas = LOCAL_THETAS[::2] if quick else LOCAL_THETAS
    local = {f"{W:g}": {"spacing": local_spacing(W, H),
                        "rows": theta_sweep(W, local_spacing(W, H), thetas, H=H, local=True)}
             for W, H in ((19.0, 20.0), (142.0, 140.0))}
    widths = [theta_sweep(W, 1.0, [24.0], H=max(60.0, W), profiles=True)[0]
              for W in LAMBDA_WIDTHS]       # H = max(60, W): every fit window far above the floor
    return {"sweep_w19": rows, "sweep_w19_H60": deep, "sweep_w142": wide, "local": local,
            "lambda_vs_W": {"W": LAMBDA_WIDTHS, "rows": widths, "theta_deg": 24.0,
                            "spacing": 1.0}}


# =============================================================================================
# Analysis: the numbers of figures.json, from a cache (the same after a compute and a replot)
# =============================================================================================
def wall_record(walls: dict | None) -> dict | None:
    """The stick/slip split of the left wall (the right one mirrors it; ``symmetric`` says
    whether it does): the deepest slipping node, the shallowest sticking node and their
    midpoint, the boundary drawn in the figures (None: the wall slips down to the floor)."""
    if not walls:
        return None
    left = walls["left"]
    keys = ("stick_from_depth", "slip_to_depth", "n_stick", "n_slip")
    rec = {k: left[k] for k in keys}
    rec["symmetric"] = all(left[k] == walls["right"][k] for k in keys)
    s, p = left["stick_from_depth"], left["slip_to_depth"]
    rec["boundary_depth"] = None if s is None else (0.0 if p is None else 0.5 * (s + p))
    return rec


def cutoff_depth(z, v_wall, ratio: float = 1e-6):
    """First depth where v_wall falls below ratio times its top value (None if it never does)."""
    below = np.flatnonzero(v_wall < ratio * v_wall[0])
    return float(z[below[0]]) if below.size else None


FLOOR_CUT = 5.0
"""The local curves stop before v_wall first falls below FLOOR_CUT times the creep floor (the
bend into the floor begins below about 3 times it)."""


def floor_cut_index(run: dict) -> int | None:
    """Index of the first depth where the local law's v_wall reaches its creep floor (the
    regularised wall's slip velocity), None for a run without a floor."""
    delta = run.get("wall_slip_delta") or 0.0
    if run["kind"] != "local" or delta <= 0:
        return None
    below = np.flatnonzero(run["profiles"]["v_wall"] < FLOOR_CUT * delta)
    return int(below[0]) if below.size else None


def fig2_comparisons(runs: dict) -> dict:
    """The numbers docs/validation.md quotes: steady against dynamic on v_wall, and the depths at
    which each model's v_wall drops below 1e-4 and 1e-6 of its surface value (the local
    cut-off; the regularised local law leaves a creep floor near 1e-6), and the depth where the
    local curve is cut in the figure."""
    out = {}
    st = runs.get("steady NGF")
    dyn = next((d for k, d in runs.items() if d["kind"] == "dynamic"), None)
    if st is not None and dyn is not None:
        a, b = st["profiles"]["v_wall"], dyn["profiles"]["v_wall"]
        out["dynamic_vs_steady_max_abs_diff_v_wall_over_max"] = float(np.max(np.abs(b - a)) / a.max())
        out["dynamic_vs_steady_Q_star_rel_diff"] = dyn["scalars"]["Q_star"] / st["scalars"]["Q_star"] - 1
    for k, d in runs.items():
        for ratio in (1e-4, 1e-6):   # 1e-4: above the local law's creep floor (about 1e-6)
            out[f"depth_v_wall_below_{ratio:.0e}_of_surface [{k}]"] = cutoff_depth(
                d["profiles"]["z"], d["profiles"]["v_wall"], ratio)
        cut = floor_cut_index(d)
        if d["kind"] == "local":
            out[f"depth_v_wall_below_{FLOOR_CUT:g}x_creep_floor [{k}]"] = (
                None if cut is None else float(d["profiles"]["z"][cut]))
            out["creep_floor_v"] = d["wall_slip_delta"]
    return out


def record_fig2(c: dict) -> dict:
    rec = {}
    for angle, a in c["angles"].items():
        r = {k: dict(run["scalars"], wall=wall_record(run["walls"])) for k, run in a["runs"].items()}
        r["comparisons"] = fig2_comparisons(a["runs"])
        rec[f"fig2_theta{angle}"] = r
    return rec


def record_fig3(c: dict) -> dict:
    return {"fig3": {q: dict(run["scalars"], wall=wall_record(run["walls"]))
                     for q, run in c["runs"].items()}}


def power_fit(ws, ls) -> dict | None:
    """Least-squares l = exp(c) w^p over the points with l given (at least 3): the exponent p,
    its standard error, c, and the points used; None with fewer points."""
    pts = [(w, l) for w, l in zip(ws, ls) if l]
    if len(pts) < 3:
        return None
    w, lam = zip(*pts)
    (p, c), cov = np.polyfit(np.log(w), np.log(lam), 1, cov=True)
    return {"W": list(w), "lambda": list(lam), "exponent": float(p),
            "stderr": float(np.sqrt(cov[0, 0])), "log_prefactor": float(c)}


def fixed_power_fit(ws, ls, p: float = 0.25) -> dict:
    """Least-squares prefactor of l = C w^p with p fixed (in ln: the mean of ln l - p ln w) and
    the rms of the residual in ln l."""
    r = np.log(ls) - p * np.log(ws)
    c = float(r.mean())
    return {"exponent": p, "prefactor": math.exp(c), "log_prefactor": c,
            "rms_log_residual": float(np.sqrt(np.mean((r - c) ** 2)))}


def collapse(a: list[dict], b: list[dict]) -> dict:
    """Largest differences between two Fig. 4 curves over their common range of Q'.

    tan(theta) and ln v'_max of curve b are interpolated linearly in ln Q' onto the points of
    curve a that lie inside b's range of Q'."""
    if len(a) < 2 or len(b) < 2:
        return {}
    qa = np.log([r["Q_prime"] for r in a])
    qb = np.log([r["Q_prime"] for r in b])
    order = np.argsort(qb)
    inside = (qa >= qb.min()) & (qa <= qb.max())
    if not inside.any():
        return {}
    ta = np.tan(np.radians([r["theta_deg"] for r in a]))[inside]
    tb = np.interp(qa[inside], qb[order], np.tan(np.radians([r["theta_deg"] for r in b]))[order])
    va = np.log([r["v_max_prime"] for r in a])[inside]
    vb = np.interp(qa[inside], qb[order], np.log([r["v_max_prime"] for r in b])[order])
    return {"Q_prime_range": [float(np.exp(qa[inside].min())), float(np.exp(qa[inside].max()))],
            "points": int(inside.sum()),
            "max_abs_diff_tan_theta": float(np.max(np.abs(ta - tb))),
            "max_rel_diff_tan_theta": float(np.max(np.abs(ta / tb - 1))),
            "max_rel_diff_v_max_prime": float(np.max(np.abs(np.exp(va - vb) - 1)))}


def window_fit(z, vc, window) -> tuple[float, float] | None:
    """(slope, intercept) of the least-squares line ln v_center = a + s z over ``window``."""
    sel = (z >= window[0]) & (z <= window[1]) & (vc > 0)
    if sel.sum() < 3:
        return None
    s, a = np.polyfit(z[sel], np.log(vc[sel]), 1)
    return float(s), float(a)


def record_lambda_vs_W(lw: dict) -> dict:
    rows, widths = lw["rows"], lw["W"]
    lam = [r["lambda"] for r in rows]
    rec = {"W": widths, "lambda": lam, "theta_deg": lw["theta_deg"], "spacing": lw["spacing"],
           "H": [r["H"] for r in rows], "z_top": [r["lambda_window"][0] for r in rows],
           "wall": [r["wall"] for r in rows], "by_window": {}}
    for L in LAMBDA_WINDOWS:       # the exponent's dependence on the fit window
        fit = power_fit(widths, [r["lambda_by_window"].get(f"{L:g}") for r in rows])
        if fit:
            rec["by_window"][f"{L:g}"] = {k: fit[k] for k in ("W", "lambda", "exponent", "stderr")}
    fit = power_fit(widths, lam)
    if fit:
        rec["fit_exponent"], rec["fit_exponent_stderr"] = fit["exponent"], fit["stderr"]
        rec["fit_log_prefactor"] = fit["log_prefactor"]
    ok = [(w, l) for w, l in zip(widths, lam) if l]
    if len(ok) >= 2:
        rec["quarter_power_fit"] = fixed_power_fit(*zip(*ok))
    return rec


def record_fig45(c: dict) -> dict:
    rows, deep, wide = c["sweep_w19"], c["sweep_w19_H60"], c["sweep_w142"]
    loc19, loc142 = c["local"]["19"], c["local"]["142"]
    lam = np.array([r["lambda"] for r in deep if r["lambda"]])
    return {"sweep_w19": rows, "sweep_w19_H60": deep, "sweep_w142": wide,
            "sweep_local_w19": dict(loc19), "sweep_local_w142": dict(loc142),
            "fig4_collapse": collapse(rows, wide),
            "fig4_collapse_local": collapse(loc19["rows"], loc142["rows"]),
            "lambda_vs_Q_W19_H60": {"mean": float(lam.mean()),
                                    "relative_spread": float((lam.max() - lam.min()) / lam.mean())},
            "lambda_vs_W": record_lambda_vs_W(c["lambda_vs_W"]),
            "lambda_vs_W_rows": c["lambda_vs_W"]["rows"]}     # json_ready drops the profiles


RECORDS = {"fig2": record_fig2, "fig3": record_fig3, "fig45": record_fig45}


# =============================================================================================
# Plot: one function per figure, one per kind of panel; everything from a cache
# =============================================================================================
STYLE = {"font.family": "STIXGeneral", "mathtext.fontset": "stix", "font.size": 9,
         "axes.labelsize": 9, "axes.titlesize": 9, "legend.fontsize": 7.5,
         "xtick.labelsize": 8, "ytick.labelsize": 8, "lines.linewidth": 1.2,
         "lines.markersize": 4, "axes.linewidth": 0.6, "xtick.direction": "in",
         "ytick.direction": "in", "xtick.top": True, "ytick.right": True,
         "xtick.major.width": 0.6, "ytick.major.width": 0.6, "legend.frameon": False,
         "legend.handlelength": 2.6, "axes.grid": False}
DPI = 200
MODEL = {"steady": {"ls": "-", "label": "steady NGF"},
         "dynamic": {"ls": (0, (1, 1.6)), "lw": 1.5, "label": r"dynamic NGF ($t = 1000\,t_0$)"},
         "local": {"ls": (0, (5, 2.5)), "label": "local rheology"}}
ANGLE = {"26.1": {"color": "#0072B2", "marker": "o"}, "28.0": {"color": "#D55E00", "marker": "s"}}
Q_STYLE = {"4.4": ("#0072B2", "-", "o"), "15": ("#009E73", (0, (5, 2)), "s"),
           "40": ("#E69F00", (0, (5, 1.5, 1, 1.5)), "^"), "91": ("#D55E00", (0, (1, 1.3)), "D")}
STICK = {"marker": "D", "ms": 5, "mfc": "none", "mec": "k", "mew": 0.9, "ls": "none", "zorder": 6}
V_LABEL = r"$v/\sqrt{Gd}$"
V_WALL_LABEL = r"$v_{\rm wall}/\sqrt{Gd}$"
ISOLINE_NOTE = r"(a), (b): solid isolines at the colour levels, dashed $v/\sqrt{Gd} = 10^{-k}$"
Z_LABEL = r"$z/d$"


def panel_letter(ax, letter: str):
    ax.text(-0.02, 1.015, f"({letter})", transform=ax.transAxes, ha="right", va="bottom",
            fontsize=10)


def nice_step(vmax: float, n: int) -> float:
    """A round step (1, 2, 2.5, 5 x 10^k) that splits [0, vmax] into at most about n parts."""
    raw = vmax / n
    mag = 10.0 ** math.floor(math.log10(raw))
    return next(m * mag for m in (1.0, 2.0, 2.5, 5.0, 10.0) if m * mag >= raw * 0.999)


def field_levels(vmax: float) -> tuple[np.ndarray, np.ndarray]:
    """Contour levels at a round step from 0 past vmax, and colour-bar ticks on every other."""
    step = nice_step(vmax, 12)
    levels = np.arange(0.0, vmax + step, step)
    return levels, levels[::2]


def stick_depth(run: dict) -> float | None:
    rec = wall_record(run["walls"])
    return rec["boundary_depth"] if rec else None


def panel_field(fig, ax, run: dict):
    """Linear contours of v, depth downwards, colour bar with round ticks, dashed isolines
    v = 10^-k; the sticking part of both side walls as a thick black bar."""
    import matplotlib.ticker as mt
    from mpl_toolkits.axes_grid1 import make_axes_locatable
    x, z, v = run["x"], run["z"], run["v"].astype(float)
    W, H = run["W"], run["H"]
    levels, ticks = field_levels(float(v.max()))
    X, Z = np.meshgrid(x, z)
    cf = ax.contourf(X, Z, v, levels=levels, cmap="viridis")
    ax.contour(X, Z, v, levels=levels[1:], colors="w", linewidths=0.35, alpha=0.8)
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    depth_ticks(ax, H)
    ax.set_aspect("equal")
    ax.set(xlabel=r"$x/d$", ylabel=Z_LABEL)
    cax = make_axes_locatable(ax).append_axes("right", size="5%", pad=0.08)
    cb = fig.colorbar(cf, cax=cax, ticks=ticks)
    cb.ax.set_title(V_LABEL, fontsize=8, pad=4, loc="left")
    cb.ax.tick_params(labelsize=7.5, direction="out", right=True)
    cb.ax.yaxis.set_major_formatter(mt.FormatStrFormatter("%g"))
    log_isolines(ax, X, Z, v, levels[1])
    zs = stick_depth(run)
    if zs is not None:
        for xw in (0.0, W):
            ax.plot([xw, xw], [zs, H], color="k", lw=3.0, solid_capstyle="butt", clip_on=False,
                    zorder=5)
        ax.text(0.03 * W, 0.5 * (zs + H), "stick", rotation=90, color="w", fontsize=7,
                ha="left", va="center")
    return cf


def log_isolines(ax, X, Z, v, step_linear: float):
    """Dashed isolines v = 10^-k below the first linear level (k a multiple of 1, 2, 4, 5, 10
    or 20, at most six of them), labelled at x = 0.7 W: the creeping bulk, invisible on the
    linear colour scale."""
    if not (v > 0).any():
        return
    top = math.floor(math.log10(step_linear) - 1e-9)
    bottom = math.ceil(math.log10(float(v[v > 0].min())))
    span = top - bottom
    if span < 1:
        return
    step = next(k for k in (1, 2, 4, 5, 10, 20) if span / k < 6)
    exps = [e for e in range(top, bottom - 1, -1) if e % step == 0]
    if not exps:
        return
    lv = np.log10(np.maximum(v, 1e-300))
    cs = ax.contour(X, Z, lv, levels=sorted(exps), colors="0.85", linewidths=0.6,
                    linestyles=[(0, (3, 2))])
    i_lab = int(np.argmin(np.abs(X[0] - 0.7 * X[0, -1])))     # labels at x = 0.7 W
    places = [(X[0, i_lab], float(np.interp(-e, -lv[:, i_lab], Z[:, 0]))) for e in sorted(exps)
              if lv[:, i_lab].min() < e < lv[:, i_lab].max()]
    places = [p for p in places if p[1] < 0.96 * Z[-1, 0]]     # no label on the floor
    ax.clabel(cs, fmt=lambda e: rf"$10^{{{int(round(e))}}}$", fontsize=6.5, inline=True,
              inline_spacing=2, manual=places)


def v_wall_curve(run: dict):
    """(z, v_wall) with the local law's curve cut where it reaches its creep floor, and the
    point (v_wall, z) of the stick/slip boundary or None."""
    z, vw = run["profiles"]["z"], run["profiles"]["v_wall"]
    zs = stick_depth(run)
    stick = None if zs is None else (float(np.interp(zs, z, vw)), zs)
    cut = floor_cut_index(run)
    if cut is not None:
        z, vw = z[:cut], vw[:cut]
    return z, vw, stick


def draw_v_wall(ax, run: dict, log: bool, color, marker, ls, lw=1.2, z_shown=None):
    """v_wall(z) with sparse markers (about nine over the depth shown) and the stick/slip
    boundary; the local law's curve ends with a bar where it was cut at the creep floor."""
    z, vw, stick = v_wall_curve(run)
    vv = np.where(vw > 0, vw, np.nan) if log else vw
    shown = np.count_nonzero(z <= (z_shown or z[-1]))
    every = max(1, shown // 9)
    ax.plot(vv, z, color=color, ls=ls, lw=lw, marker=marker, markevery=(every // 2, every),
            ms=3.2, mfc="white", mew=0.8)
    if stick is not None and (stick[0] > 0 or not log):
        ax.plot([stick[0]], [stick[1]], **STICK)
    if floor_cut_index(run) is not None:            # the cut end of the local curve
        ax.plot([vv[-1]], [z[-1]], marker="|", color=color, ms=7, mew=1.2, ls="none")


def depth_ticks(ax, H: float):
    """Depth ticks at a round step (5 d for H = 20, 20 d for H = 140)."""
    import matplotlib.ticker as mt
    ax.yaxis.set_major_locator(mt.MultipleLocator(nice_step(H, 6)))
    ax.yaxis.set_major_formatter(mt.FormatStrFormatter("%g"))


def style_depth_axis(ax, H: float, log: bool):
    ax.set_ylim(H, 0)
    depth_ticks(ax, H)
    ax.set_ylabel(Z_LABEL)
    ax.set_xlabel(V_WALL_LABEL)
    if log:
        ax.set_xscale("log")


def proxy(**kw):
    from matplotlib.lines import Line2D
    return Line2D([], [], **kw)


def model_handles(kinds) -> list:
    return [proxy(color="k", ls=MODEL[k]["ls"], lw=MODEL[k].get("lw", 1.2), label=MODEL[k]["label"])
            for k in kinds]


def angle_handles(angles) -> list:
    return [proxy(color=ANGLE[a]["color"], marker=ANGLE[a]["marker"], mfc="white", ms=3.5,
                  ls="-", label=rf"$\theta = {a}^\circ$") for a in angles]


def stick_handle():
    return proxy(**dict(STICK, label="stick/slip boundary on the wall"))


def floor_line(ax, floor: float):
    ax.axvline(floor, color="0.55", lw=0.8, ls=(0, (4, 2, 1, 2)), zorder=0)


def fig2_local_note(c: dict) -> str:
    """The label of the local-rheology grid when it differs from the figure's spacing."""
    sps = {run["spacing"][0] for a in c["angles"].values() for run in a["runs"].values()
           if run["kind"] == "local"}
    return "" if sps <= {c["spacing"]} else f" ({', '.join(f'{s:g}' for s in sorted(sps))} d)"


def fig2_profile_panels(ax_lin, ax_log, c: dict, angles) -> list:
    """(c) linear and (d) semi-log v_wall(z) of every model at ``angles``; returns the legend
    handles (line style: model; colour and marker: angle)."""
    floor = None
    for angle in angles:
        for run in c["angles"][angle]["runs"].values():
            m = MODEL[run["kind"]]
            for ax, log in ((ax_lin, False), (ax_log, True)):
                draw_v_wall(ax, run, log, ANGLE[angle]["color"], ANGLE[angle]["marker"], m["ls"],
                            m.get("lw", 1.2))
            if run["kind"] == "local":
                floor = run["wall_slip_delta"]
    H = next(iter(c["angles"][angles[0]]["runs"].values()))["H"]
    style_depth_axis(ax_lin, H, False)
    style_depth_axis(ax_log, H, True)
    ax_lin.set_xlim(left=0)
    ax_log.set_xlim(1e-7, 5)
    if floor:
        floor_line(ax_log, floor)
        ax_log.text(floor * 1.3, 0.98 * H, r"creep floor $100\,\varepsilon^2$",
                    rotation=90, fontsize=7, color="0.35", ha="left", va="bottom")
    kinds = [k for k in MODEL if any(r["kind"] == k for a in angles
                                     for r in c["angles"][a]["runs"].values())]
    handles = model_handles(kinds)
    if "local" in kinds and fig2_local_note(c):
        handles[-1].set_label(handles[-1].get_label() + fig2_local_note(c))
    return handles + angle_handles(angles) + [stick_handle()]


def fig2_figure(c: dict, path: Path):
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(6.9, 6.6))
    gs = fig.add_gridspec(2, 2, height_ratios=[1.0, 1.0], hspace=0.32, wspace=0.32)
    angles = [a for a in ANGLE if a in c["angles"] and "steady NGF" in c["angles"][a]["runs"]]
    for k, angle in enumerate(angles):
        ax = fig.add_subplot(gs[0, k])
        panel_field(fig, ax, c["angles"][angle]["runs"]["steady NGF"])
        ax.set_title(rf"steady NGF, $\theta = {angle}^\circ$")
        panel_letter(ax, "ab"[k])
    ax_lin, ax_log = fig.add_subplot(gs[1, 0]), fig.add_subplot(gs[1, 1])
    ax_lin.legend(handles=fig2_profile_panels(ax_lin, ax_log, c, angles), loc="lower right")
    panel_letter(ax_lin, "c")
    panel_letter(ax_log, "d")
    fig.text(0.5, 0.005, rf"$W = 19d$, $H = 20d$, grid ${c['spacing']:g}\,d$. " + ISOLINE_NOTE
             + r"; $v_{\rm wall} = v(x = d, z)$", ha="center", va="bottom", fontsize=8)
    save(fig, path)


def fig2_angle_figure(c: dict, angle: str, path: Path):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 3, figsize=(9.0, 3.1),
                           gridspec_kw={"wspace": 0.38, "width_ratios": [1.3, 1.0, 1.0]})
    panel_field(fig, ax[0], c["angles"][angle]["runs"]["steady NGF"])
    ax[0].set_title(rf"steady NGF, $\theta = {angle}^\circ$")
    handles = fig2_profile_panels(ax[1], ax[2], c, [angle])
    fig.legend(handles=handles, loc="upper center", bbox_to_anchor=(0.5, 0.0), ncol=5,
               columnspacing=1.2)
    for a, letter in zip(ax, "abc"):
        panel_letter(a, letter)
    save(fig, path)


def plot_fig2(c: dict):
    fig2_figure(c, FIG / "fig2.png")
    for angle in c["angles"]:
        if "steady NGF" in c["angles"][angle]["runs"]:
            fig2_angle_figure(c, angle, FIG / f"fig2_theta{angle}.png")


def q_label(q: str, run: dict) -> str:
    th = run["scalars"]["control"]["theta_deg"]
    return rf"$Q^* = {q}$ ($\theta = {th:.2f}^\circ$)"


def flowing_depth(runs: dict) -> float:
    """Depth (a multiple of 10 d) over which every v_wall falls to 1 % of its surface value,
    deep enough to show every stick/slip boundary."""
    deepest = 0.0
    for run in runs.values():
        d = cutoff_depth(run["profiles"]["z"], run["profiles"]["v_wall"], 1e-2)
        deepest = max(deepest, d or run["H"], stick_depth(run) or 0.0)
    return min(10.0 * math.ceil(deepest / 10.0 + 1e-9), max(r["H"] for r in runs.values()))


def fig3_figure(c: dict, path: Path):
    import matplotlib.pyplot as plt
    import matplotlib.ticker as mt
    runs = c["runs"]
    fig = plt.figure(figsize=(6.9, 6.4))
    gs = fig.add_gridspec(2, 6, height_ratios=[1.05, 1.0], hspace=0.36, wspace=1.4)
    shown = [q for q in (FIG3_TARGETS[0], FIG3_TARGETS[-1]) if q in runs]
    for k, q in enumerate(shown):
        ax = fig.add_subplot(gs[0, 3 * k:3 * k + 3])
        panel_field(fig, ax, runs[q])
        ax.set_title(q_label(q, runs[q]))
        panel_letter(ax, "ab"[k])
    ax_lin, ax_log, ax_surf = (fig.add_subplot(gs[1, 2 * k:2 * k + 2]) for k in range(3))
    z_flow = flowing_depth(runs)
    for q, run in runs.items():
        col, ls, mk = Q_STYLE[q]
        draw_v_wall(ax_lin, run, False, col, mk, ls, z_shown=z_flow)
        draw_v_wall(ax_log, run, True, col, mk, ls)
        pr = run["profiles"]
        n = max(1, pr["x"].size // 8)
        ax_surf.plot(pr["x"], pr["v_surf"], color=col, ls=ls, marker=mk, markevery=(n // 2, n),
                     ms=3.2, mfc="white", mew=0.8, label=q_label(q, run))
    W, H = next(iter(runs.values()))["W"], next(iter(runs.values()))["H"]
    style_depth_axis(ax_lin, z_flow, False)
    ax_lin.set_xlim(left=0)
    style_depth_axis(ax_log, H, True)
    ax_log.xaxis.set_major_locator(mt.LogLocator(numticks=6))
    ax_surf.set(xlabel=r"$x/d$", ylabel=r"$v_{\rm surf}/\sqrt{Gd}$", xlim=(0, W))
    ax_surf.set_ylim(bottom=0)
    ax_surf.set_xticks([0.0, 0.25 * W, 0.5 * W, 0.75 * W, W])      # walls, quarters, centre
    ax_surf.set_xticklabels(["0", "", f"{0.5 * W:g}", "", f"{W:g}"])
    handles = [proxy(color=Q_STYLE[q][0], ls=Q_STYLE[q][1], marker=Q_STYLE[q][2], mfc="white",
                     ms=3.2, label=q_label(q, runs[q])) for q in runs]
    fig.legend(handles=handles + [stick_handle()], loc="lower center", ncol=3,
               bbox_to_anchor=(0.5, -0.005), columnspacing=1.2)
    for a, letter in zip((ax_lin, ax_log, ax_surf), "cde"):
        panel_letter(a, letter)
    fig.text(0.5, 0.0, rf"$W = 142d$, $H = 140d$, grid ${c['spacing']:g}\,d$, $\theta$ by "
             r"flow-rate control. " + ISOLINE_NOTE, ha="center", va="top", fontsize=8)
    fig.subplots_adjust(bottom=0.17, top=0.96, left=0.09, right=0.98)
    save(fig, path)


def plot_fig3(c: dict):
    if c["runs"]:
        fig3_figure(c, FIG / "fig3.png")


def tan_deg(th):
    return np.tan(np.radians(th))


def fig4_curves(c: dict, fig3: dict | None) -> list:
    """(label, Q', tan theta, v'_max, style) for every curve of fig4."""
    def cols(rows):
        return ([r["Q_prime"] for r in rows], tan_deg([r["theta_deg"] for r in rows]),
                [r["v_max_prime"] for r in rows])
    loc = c["local"]
    out = [(r"NGF, $W = 19d$ ($0.25\,d$)", *cols(c["sweep_w19"]),
            dict(color="#0072B2", ls="-", marker="o", ms=3.5, mfc="white")),
           (r"NGF, $W = 142d$ ($1\,d$)", *cols(c["sweep_w142"]),
            dict(color="#D55E00", ls=(0, (5, 2)), marker="s", ms=3.5, mfc="white"))]
    if fig3:
        runs = list(fig3.values())
        out.append((r"NGF, $W = 142d$ ($0.5\,d$, fig. 3 runs)",
                    [r["Q_prime"] for r in runs], tan_deg([r["control"]["theta_deg"] for r in runs]),
                    [r["v_max_prime"] for r in runs],
                    dict(color="k", ls="none", marker="^", ms=5)))
    for W, st in (("19", dict(color="#009E73", ls=(0, (1, 1.3)), lw=1.5, marker="x", ms=4.5)),
                  ("142", dict(color="#CC79A7", ls="none", marker="D", ms=5.5, mfc="none",
                               mew=1.0))):
        rows = loc[W]["rows"]
        if rows:
            out.append((rf"local, $W = {W}d$ (${loc[W]['spacing'][0]:.2g}\,d$, "
                        rf"{LOCAL_CELLS} cells across)", *cols(rows), st))
    return out


def fig4_figure(c: dict, fig3: dict | None, path: Path):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(6.9, 3.2), gridspec_kw={"wspace": 0.3})
    for label, qp, tt, vm, st in fig4_curves(c, fig3):
        ax[0].plot(qp, tt, label=label, **st)
        ax[1].plot(qp, vm, label=label, **st)
    ax[0].set_xscale("log")
    ax[1].set_xscale("log")
    ax[1].set_yscale("log")
    ax[0].set(xlabel=r"$Q' = Q^*/(W/d)^{5/2}$", ylabel=r"$\tan\theta$")
    ax[1].set(xlabel=r"$Q' = Q^*/(W/d)^{5/2}$", ylabel=r"$v'_{\max} = v_{\max}/(\sqrt{Gd}\,(W/d)^{3/2})$")
    for a, letter in zip(ax, "ab"):
        panel_letter(a, letter)
    handles, labels = ax[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, bbox_to_anchor=(0.5, -0.01),
               columnspacing=1.5)
    fig.subplots_adjust(bottom=0.33, top=0.93, left=0.09, right=0.98)
    save(fig, path)


def fig5_Q_panel(ax, c: dict):
    rows, deep = c["sweep_w19"], c["sweep_w19_H60"]
    q = lambda rr: [r["Q_prime"] for r in rr]                    # noqa: E731
    ax.plot(q(rows), [r["h_flow"] for r in rows], color="#0072B2", ls="-", marker="o",
            mfc="white", label=r"$h/d$ ($H = 20d$)")
    ax.plot(q(rows), [r["lambda"] or np.nan for r in rows], color="#D55E00", ls=(0, (5, 2)),
            marker="s", mfc="white", label=r"$\lambda/d$ ($H = 20d$)")
    ax.plot(q(deep), [r["lambda"] or np.nan for r in deep], color="#009E73", ls=(0, (1, 1.3)),
            lw=1.5, marker="^", label=r"$\lambda/d$ ($H = 60d$, $0.5\,d$)")
    ax.set_xscale("log")
    ax.set(xlabel=r"$Q'$", ylabel=r"$h/d$, $\lambda/d$", ylim=(0, None))
    ax.legend(loc="upper left")
    ax.set_title(r"$W = 19d$, $0.25\,d$", fontsize=8)


def fig5_W_panel(ax, c: dict, rec: dict):
    import matplotlib.ticker as mt
    rows = c["lambda_vs_W"]["rows"]
    W = np.array(rec["W"])
    ww = np.geomspace(W.min() * 0.9, W.max() * 1.1, 50)
    if "fit_exponent" in rec:
        p, e = rec["fit_exponent"], rec["fit_exponent_stderr"]
        ax.plot(ww, math.exp(rec["fit_log_prefactor"]) * ww**p, color="k", ls="-", lw=0.9,
                label=rf"fit $\propto W^{{{p:.2f} \pm {e:.2f}}}$")
    if "quarter_power_fit" in rec:
        qf = rec["quarter_power_fit"]
        ax.plot(ww, qf["prefactor"] * ww**0.25, color="k", ls=(0, (5, 2.5)), lw=0.9,
                label=rf"${qf['prefactor']:.2f}\,(W/d)^{{1/4}}$ (fitted prefactor)")
    ax.plot(W, rec["lambda"], "o", color="#0072B2", ms=5, label=r"$5d$ window (default)")
    for L, mk in (("10", "s"), ("20", "^")):
        lam = [r["lambda_by_window"].get(L, np.nan) for r in rows]
        ax.plot(W, lam, mk, color="0.35", mfc="none", ms=4.5, label=rf"${L}d$ window")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.xaxis.set_major_locator(mt.FixedLocator(W))
    ax.xaxis.set_major_formatter(mt.FormatStrFormatter("%g"))
    ax.xaxis.set_minor_formatter(mt.NullFormatter())
    ax.yaxis.set_major_locator(mt.FixedLocator([1.5, 2, 3, 4, 5]))
    ax.yaxis.set_major_formatter(mt.FormatStrFormatter("%g"))
    ax.yaxis.set_minor_formatter(mt.NullFormatter())
    ax.set(xlabel=r"$W/d$", ylabel=r"$\lambda/d$")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(rf"NGF, $\theta = {c['lambda_vs_W']['theta_deg']:g}^\circ$, $1\,d$, "
                 r"$H = \max(60d, W)$", fontsize=8)


WIDTH_STYLE = ["-", (0, (5, 2)), (0, (5, 1.5, 1, 1.5)), (0, (1, 1.3)), (0, (8, 2, 1, 2, 1, 2))]
WIDTH_COLOR = ["#0072B2", "#009E73", "#E69F00", "#D55E00", "#CC79A7"]
TAIL_RANGE = (-6.0, 30.0)


def tail_curves(c: dict):
    """(W, z - z_top, ln(v_c / v_c(z_top)), window length, fit line or None) per width."""
    out = []
    for r, W in zip(c["lambda_vs_W"]["rows"], c["lambda_vs_W"]["W"]):
        z, vc = r["z"], r["v_center"]
        lo, hi = r["lambda_window"]
        keep = (vc > 0) & (z <= floor_margin_depth(r["H"]))
        lv0 = np.interp(lo, z[keep], np.log(vc[keep]))
        fit = window_fit(z, vc, (lo, hi))
        line = None
        if fit:
            zz = np.array([lo, hi])
            line = (zz - lo, fit[1] + fit[0] * zz - lv0)
        out.append((W, z[keep] - lo, np.log(vc[keep]) - lv0, hi - lo, line, z[keep], vc[keep]))
    return out


def fit_slope(line) -> float:
    (s0, s1), (l0, l1) = line
    return (l1 - l0) / (s1 - s0)


def fig5_tail_panels(ax_ln, ax_loc, c: dict):
    curves = tail_curves(c)
    for k, (W, s, lv, L, line, z, vc) in enumerate(curves):
        st = dict(color=WIDTH_COLOR[k], ls=WIDTH_STYLE[k], lw=1.1)
        ax_ln.plot(s, lv, label=rf"$W = {W:g}d$", **st)
        if line is not None:
            ax_ln.plot(*line, color="k", lw=0.7, ls="-", zorder=4)
        local = -1.0 / np.gradient(np.log(vc), z)
        ax_loc.plot(s, np.where(local > 0, local, np.nan), **st)
        if line is not None:                       # the fitted lambda over its window
            ax_loc.plot([0.0, L], [-1.0 / fit_slope(line)] * 2, color="k", lw=0.9, zorder=4)
    L = curves[0][3] if curves else 5.0
    for ax in (ax_ln, ax_loc):
        ax.axvspan(0.0, L, color="0.85", zorder=0, lw=0)
        ax.set_xlim(*TAIL_RANGE)
        ax.set_xlabel(r"$(z - z_{\rm top})/d$")
    ax_ln.text(0.5 * L, 1.0, "fit\nwindow", ha="center", va="top", fontsize=7,
               transform=ax_ln.get_xaxis_transform())
    ax_ln.set_ylim(-16, 4)
    ax_ln.set_ylabel(r"$\ln\,[v_{\rm center}(z)/v_{\rm center}(z_{\rm top})]$")
    ax_ln.legend(loc="lower left", fontsize=7)
    ax_loc.set_ylim(0, 8)
    ax_loc.set_title(r"local decay length (styles as in (c)); black: fitted $\lambda$",
                     fontsize=8, loc="left")
    ax_loc.set_ylabel(r"$-(\mathrm{d}\ln v_{\rm center}/\mathrm{d}z)^{-1}/d$")
    ax_ln.plot([], [], color="k", lw=0.7, label="least-squares line")
    ax_ln.legend(loc="lower left", fontsize=7)


def fig5_figure(c: dict, rec: dict, path: Path):
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(2, 2, figsize=(6.9, 6.2), gridspec_kw={"hspace": 0.42, "wspace": 0.3})
    fig5_Q_panel(ax[0, 0], c)
    fig5_W_panel(ax[0, 1], c, rec)
    fig5_tail_panels(ax[1, 0], ax[1, 1], c)
    ax[1, 0].set_title(r"centre line, $\theta = 24^\circ$; $z_{\rm top}$: top of the creeping zone",
                       fontsize=8, loc="left")
    for a, letter in zip(ax.flat, "abcd"):
        panel_letter(a, letter)
    fig.subplots_adjust(top=0.95, bottom=0.08, left=0.09, right=0.98)
    save(fig, path)


def plot_fig45(c: dict, rec: dict):
    fig3 = load_cache("fig3")
    fig3_scalars = ({q: r["scalars"] for q, r in fig3["runs"].items()} if fig3 else
                    old_record().get("fig3", {}))
    fig3_scalars = {q: s for q, s in fig3_scalars.items() if "control" in s} or None
    fig4_figure(c, fig3_scalars, FIG / "fig4.png")
    fig5_figure(c, rec["lambda_vs_W"], FIG / "fig5.png")


def plot_group(group: str, c: dict, rec: dict):
    import matplotlib.pyplot as plt
    with plt.rc_context(STYLE):
        if group == "fig2":
            plot_fig2(c)
        elif group == "fig3":
            plot_fig3(c)
        else:
            plot_fig45(c, rec)


def save(fig, path: Path):
    import matplotlib.pyplot as plt
    from ngfpetsc.output import atomic_path
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png", bbox_inches="tight", pad_inches=0.04)
    plt.close(fig)


# =============================================================================================
# Driver
# =============================================================================================
COMPUTE = {"fig2": compute_fig2, "fig3": compute_fig3, "fig45": compute_fig45}
RECORD_PATH = FIG / "figures.json"


def old_record() -> dict:
    return json.loads(RECORD_PATH.read_text()) if RECORD_PATH.exists() else {}


def write_record(record: dict):
    """figures.json: the old record updated (--only and --replot keep the other groups)."""
    from ngfpetsc.output import atomic_path
    merged = old_record()
    merged.update(record)
    with atomic_path(RECORD_PATH) as tmp:
        tmp.write_text(json.dumps(merged, indent=2, default=float) + "\n")


def json_ready(tree):
    """The record without numpy arrays (profiles stay in the cache only)."""
    if isinstance(tree, dict):
        return {k: json_ready(v) for k, v in tree.items() if not isinstance(v, np.ndarray)}
    if isinstance(tree, list):
        return [json_ready(v) for v in tree]
    return tree.item() if isinstance(tree, np.generic) else tree


def make_group(group: str, replot: bool, quick: bool) -> tuple[dict | None, float]:
    """The cache of one group (computed, or loaded with --replot) and the compute time."""
    if replot:
        c = load_cache(group)
        if c is None:
            print(f"{group}: no cache ({CACHE / (group + '.npz')}); run without --replot first",
                  flush=True)
        return c, 0.0
    t1 = time.perf_counter()
    c = dict(COMPUTE[group](quick), mode="quick" if quick else "full")
    seconds = round(time.perf_counter() - t1, 1)
    save_cache(group, c)
    return c, seconds


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="fig2,fig3,fig4,fig5")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--replot", action="store_true",
                    help="redraw from runs/paper/results/figures_cache/ without solving")
    a = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    FIG.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    todo = set(a.only.split(","))
    timing = {"mode": "quick" if a.quick else "full", "ranks": 1}
    whole = todo >= {"fig2", "fig3", "fig4", "fig5"}
    # wall time per figure group (one process, this machine); a partial run (--only) keeps
    # the record of the last whole run and files its own times apart; --replot keeps both
    record: dict = {} if a.replot else {"timing_s" if whole else "timing_s_partial": timing}
    modes = old_record().get("figure_modes", {})
    for group, figs in GROUPS.items():
        if not todo & set(figs):
            continue
        print(f"{TIMING_NAMES[group]}: {'replotting' if a.replot else 'started'}", flush=True)
        c, seconds = make_group(group, a.replot, a.quick)
        if c is None:
            continue
        rec = json_ready(RECORDS[group](c))
        plot_group(group, c, rec)
        record.update(rec)
        modes[TIMING_NAMES[group]] = c.get("mode")
        record["figure_modes"] = modes
        if not a.replot:
            timing[TIMING_NAMES[group]] = seconds
        write_record(record)            # after every group: a later failure keeps what was made
        print(f"{TIMING_NAMES[group]}: done (total {time.perf_counter() - t0:.0f} s)", flush=True)
    if whole and not a.replot:
        timing["total"] = round(time.perf_counter() - t0, 1)
        write_record(record)
    print(f"figures written to {FIG} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    from ngfpetsc import interrupt
    interrupt.install()     # Ctrl-C stops at the next Newton step (the files written stay whole)
    try:
        main()
    except KeyboardInterrupt:
        print("figures: interrupted (Ctrl-C); the figures and caches written so far are complete",
              file=sys.stderr)
        sys.exit(130)
