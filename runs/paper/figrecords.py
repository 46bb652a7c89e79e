"""The numbers of ``docs/figures/figures.json``, from a cache (the same after a compute and a
replot): ``record_fig2``, ``record_fig3`` and ``record_fig45`` (one per figure group, in
``RECORDS``) with the wall stick/slip split, the cut-off depths, the lambda(W) power-law fits
and the fig4 collapse measures; and the file itself (``old_record`` reads it, ``write_record``
merges a record into it, ``json_ready`` leaves out the arrays)."""
from __future__ import annotations

import json
import math

import numpy as np

from figcommon import LAMBDA_WINDOWS, RECORD_PATH
from ngfpetsc.error_estimate import LOCAL_ORDER
from ngfpetsc.quantities import (WIDTH_SCALED, decade_window, decay_length, fixed_power_law_fit,
                                 power_law_fit)

DEEP_DECADES = (6, 8)
"""The paper's own lambda, the decay at large depth: fitted on the centre line between 10^-6
and 10^-8 of its surface value (as ``runs/validation/lambda_windows.py`` does), above the
floor margin."""


def deep_lambda(row: dict) -> float | None:
    """lambda over the :data:`DEEP_DECADES` window of a row's centre-line profile."""
    z, vc = np.asarray(row["z"], float), np.asarray(row["v_center"], float)
    window = decade_window(z, vc, *DEEP_DECADES, row["H"])
    return None if window is None else decay_length(z, vc, window)["lambda"]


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
        out["dynamic_vs_steady_max_abs_diff_v_wall_over_max"] = float(
            np.max(np.abs(b - a)) / a.max())
        out["dynamic_vs_steady_Q_star_rel_diff"] = (dyn["scalars"]["Q_star"]
                                                    / st["scalars"]["Q_star"] - 1)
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


ASYMPTOTIC_DIFF = 0.10
"""The asymptotic-range check of a local-law correction: a value is grid-corrected only where
its two grids differ by at most this fraction. Fig. 4: at 26 to 30 deg, where the three-grid
study shows Q*'s error falling like h (runs/validation/results/local_grid.md), the 38- and
19-cell Q' differ by 3 to 7 %; towards the onset (22 to 24 deg) by 10 to 57 %, where the
coarse grid is outside that range and an extrapolation would not be a correction. Fig. 2:
v_wall(z) from the surface down to where the two grids part near the stick depth."""


def grid_corrected_local(run: dict) -> dict | None:
    """The local law's v_wall(z) corrected for its grid error (issue 25 item 8): Richardson's
    extrapolation, pointwise, of the run (spacing h) and its coarser runs (2h, 4h:
    ``run["coarser"]``) at the nodes of the 2h grid (h's profile interpolated linearly to
    them), with the order of Q* observed on the three grids (where its differences are of one
    sign and it lies in 0.5 to 4), else :data:`LOCAL_ORDER` (Roache's GCI,
    ``ngfpetsc.error_estimate.richardson``; the profile itself from h and 2h, 4h entering
    through the order only). The profile is corrected from the surface down
    to the first node where the two grids differ by more than :data:`ASYMPTOTIC_DIFF`
    (towards the stick depth, where the local law's kink moves with the grid). Returns a run
    to draw (its profiles the corrected ones) with ``grid_correction``: the order, its source,
    Q*'s GCI and the depth corrected to; None without a coarser run, without Q* on every grid,
    or where the grids part at once."""
    from ngfpetsc.error_estimate import richardson
    coarser = run.get("coarser") or []
    if not coarser:
        return None
    spacings = [run["spacing"][0]] + [c["spacing"][0] for c in coarser]
    ratio = spacings[1] / spacings[0]
    q = richardson([run["scalars"]["Q_star"]] + [c["scalars"]["Q_star"] for c in coarser],
                   LOCAL_ORDER, ratio)
    if q is None:
        return None
    zf, vf = run["profiles"]["z"], run["profiles"]["v_wall"]
    zc, vc = coarser[0]["profiles"]["z"], coarser[0]["profiles"]["v_wall"]
    fine_at_c = np.interp(zc, zf, vf)
    corrected = fine_at_c + (fine_at_c - vc) / (ratio ** q["order"] - 1.0)
    outside = np.flatnonzero(np.abs(fine_at_c - vc) > ASYMPTOTIC_DIFF * np.abs(fine_at_c))
    n = int(outside[0]) if outside.size else zc.size
    if n < 2:                           # the grids part at once: nothing to draw corrected
        return None
    return dict(run, profiles=dict(run["profiles"], z=zc[:n], v_wall=corrected[:n]),
                grid_correction={"spacings": spacings, "order": q["order"],
                                 "order_source": q["order_source"],
                                 "Q_star": q["values"][0], "Q_star_corrected": q["limit"],
                                 "Q_star_gci": q["abs"],
                                 "corrected_to_depth": float(zc[n - 1])})


def record_fig2(c: dict) -> dict:
    rec = {}
    for angle, a in c["angles"].items():
        r = {k: dict(run["scalars"], wall=wall_record(run["walls"]),
                     **({"error_estimate": run["error_estimate"]} if "error_estimate" in run
                        else {}))
             for k, run in a["runs"].items()}
        for k, run in a["runs"].items():
            corrected = grid_corrected_local(run) if run["kind"] == "local" else None
            if corrected:
                r[k]["grid_correction"] = corrected["grid_correction"]
        r["comparisons"] = fig2_comparisons(a["runs"])
        rec[f"fig2_theta{angle}"] = r
    return rec


def corrected_local_sweep(loc: dict) -> dict | None:
    """A local-law sweep of fig4 corrected for its grid error (issue 25 item 8): at each angle
    solved on both grids (LOCAL_CELLS and half as many cells across), Richardson's
    extrapolation of Q' and v'_max with :data:`LOCAL_ORDER` (two grids give no
    observed order) and the refinement ratio of the two grids' cell areas, sqrt(A_2 / A_1)
    (2 at W = 19; 1.97 at W = 142, where H = 140 is no multiple of the coarse dz), and Q''s
    GCI (safety factor 3); ``corrected`` says whether the angle passes
    :data:`ASYMPTOTIC_DIFF`. None without the coarse sweep."""
    from ngfpetsc.error_estimate import richardson
    coarse = loc.get("coarse")
    if not coarse:
        return None
    (dx1, dz1), (dx2, dz2) = loc["spacing"], coarse["spacing"]
    ratio = math.sqrt(dx2 * dz2 / (dx1 * dz1))
    by_theta = {r["theta_deg"]: r for r in coarse["rows"]}
    rows = []
    for r in loc["rows"]:
        c = by_theta.get(r["theta_deg"])
        if c is None:
            continue
        q = richardson([r["Q_prime"], c["Q_prime"]], LOCAL_ORDER, ratio)
        v = richardson([r["v_max_prime"], c["v_max_prime"]], LOCAL_ORDER, ratio)
        if q is None or v is None:
            continue
        rows.append({"theta_deg": r["theta_deg"], "Q_prime": q["limit"],
                     "v_max_prime": v["limit"], "Q_prime_gci": q["abs"],
                     "v_max_prime_gci": v["abs"], "Q_prime_fine": r["Q_prime"],
                     "Q_prime_coarse": c["Q_prime"],
                     "corrected": abs(c["Q_prime"] / r["Q_prime"] - 1.0) <= ASYMPTOTIC_DIFF})
    return {"spacings": [loc["spacing"], coarse["spacing"]], "ratio": ratio,
            "order": LOCAL_ORDER, "asymptotic_diff": ASYMPTOTIC_DIFF, "rows": rows}


def local_correction_check(corrected: dict | None, W: float) -> dict | None:
    """The fig4 correction at W = 19 against the three-grid Richardson limit of the grid study
    of the same scene (``runs/validation/results/local_grid.json``: 28 deg, 0.5, 0.25 and
    0.125 d, its own eps): Q* = Q' W^(5/2) corrected from 0.5 and 1 d, the limit, the
    relative difference, and the 0.5 d value's relative error."""
    grid_study = validation_result("local_grid")
    if corrected is None or W != 19.0 or grid_study is None:
        return None
    study = grid_study["angles"].get("28.0")
    row = next((r for r in corrected["rows"] if r["theta_deg"] == 28.0), None)
    if study is None or row is None:
        return None
    limit = study["Q_star"]["richardson_limit"]
    scale = W ** WIDTH_SCALED["Q_prime"][1]
    return {"source": "runs/validation/results/local_grid.json", "theta_deg": 28.0,
            "Q_star_corrected": row["Q_prime"] * scale, "Q_star_limit": limit,
            "corrected_rel_diff": row["Q_prime"] * scale / limit - 1.0,
            "fine_rel_error": row["Q_prime_fine"] * scale / limit - 1.0,
            "gci_rel": row["Q_prime_gci"] / row["Q_prime"]}


def record_fig3(c: dict) -> dict:
    return {"fig3": {q: dict(run["scalars"], wall=wall_record(run["walls"]),
                             error_estimate=run.get("error_estimate"))
                     for q, run in c["runs"].items()}}


def gci_bar(estimate: dict | None, quantity: str, value: float) -> float:
    """The error bar of ``value`` (a quantity of ``ngfpetsc.error_estimate.QUANTITIES`` or a
    width-scaled one of ``quantities.WIDTH_SCALED``, which shares its relative error): the
    grid-convergence index ``value * rel`` of the solve's estimate; nan where there is none
    (nothing is drawn)."""
    rec = (estimate or {}).get(WIDTH_SCALED.get(quantity, (quantity,))[0])
    return value * rec["rel"] if rec and rec.get("rel") is not None else math.nan


def gci_abs(estimate: dict | None, quantity: str) -> float:
    """The grid-convergence index (absolute) of ``quantity`` in a solve's estimate; nan where
    there is none."""
    rec = (estimate or {}).get(quantity)
    return rec["abs"] if rec else math.nan


def coarse_point(estimate: dict | None, quantity: str, W: float) -> tuple[float, float]:
    """The value on the estimate's grid 2h and its bar, F_s |f_2 - limit| (the coarse
    value's distance from the Richardson limit, with the estimate's safety factor): where
    Fig. 4 draws the W = 142, 1 d sweep's own grid error, at the Fig. 3 angles solved on
    0.5 and 1 d. ``quantity`` may be width-scaled (``quantities.WIDTH_SCALED``, W in d);
    (nan, nan) without an estimate."""
    base, power = WIDTH_SCALED.get(quantity, (quantity, 0.0))
    rec = (estimate or {}).get(base)
    if not rec:
        return math.nan, math.nan
    scale = W ** -power
    f2 = rec["values"][1]
    return f2 * scale, rec["safety_factor"] * abs(f2 - rec["limit"]) * scale


def ngf_bars(rows: list[dict]) -> dict | None:
    """The largest relative bars of a Fig. 4 NGF curve (rows with ``error_estimate``) in Q'
    and v'_max, and the orders used: what docs/accuracy.md quotes."""
    est = [r["error_estimate"] for r in rows if r.get("error_estimate")]
    if not est:
        return None
    out = {}
    for q in ("Q_star", "v_max"):
        recs = [e[q] for e in est if e.get(q) and e[q].get("rel") is not None]
        if recs:
            out[q] = {"max_rel": max(r["rel"] for r in recs),
                      "min_rel": min(r["rel"] for r in recs),
                      "orders": sorted({f"{r['order']:.3g} ({r['order_source']})" for r in recs})}
    return out


def collapse(a: list[dict], b: list[dict]) -> dict:
    """Largest differences between two Fig. 4 curves over their common range of Q', and the
    range of the ratio v'_max(a) / v'_max(b) there.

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
            "max_rel_diff_v_max_prime": float(np.max(np.abs(np.exp(va - vb) - 1))),
            "v_max_prime_ratio_range": [float(np.exp(va - vb).min()),
                                        float(np.exp(va - vb).max())]}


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
        fit = power_law_fit(widths, [r["lambda_by_window"].get(f"{L:g}") for r in rows])
        if fit:
            rec["by_window"][f"{L:g}"] = {k: fit[k] for k in ("W", "lambda", "exponent", "stderr")}
    fit = power_law_fit(widths, lam)
    if fit:
        rec["fit_exponent"], rec["fit_exponent_stderr"] = fit["exponent"], fit["stderr"]
        rec["fit_log_prefactor"] = fit["log_prefactor"]
    ok = [(w, length) for w, length in zip(widths, lam) if length]
    if len(ok) >= 2:
        rec["quarter_power_fit"] = fixed_power_law_fit(*zip(*ok))
    deep = [deep_lambda(r) for r in rows]
    rec["deep"] = {"decades": list(DEEP_DECADES), "lambda": deep}
    fit = power_law_fit(widths, deep)
    if fit:
        rec["deep"].update(exponent=fit["exponent"], stderr=fit["stderr"],
                           log_prefactor=fit["log_prefactor"])
    if 19.0 in widths:             # lambda(19) by window: the claim "about 2 d" depends on it
        r19 = rows[widths.index(19.0)]
        by = {f"{L:g} d below z_top": r19["lambda_by_window"].get(f"{L:g}") for L in LAMBDA_WINDOWS}
        by["decay at large depth"] = deep[widths.index(19.0)]
        rec["lambda_19_by_window"] = by
        vals = [v for v in by.values() if v]
        rec["lambda_19_range"] = [min(vals), max(vals)]
    rec["grid_error"] = lambda_grid_error(widths, lam, lw["theta_deg"], lw["spacing"])
    return rec


def validation_result(stem: str) -> dict | None:
    """A committed study result, ``runs/validation/results/<stem>.json``; None when it is not
    there."""
    path = RECORD_PATH.parents[2] / "runs" / "validation" / "results" / f"{stem}.json"
    return json.loads(path.read_text()) if path.exists() else None


def lambda_grid_rows() -> dict:
    """The rows of the grid study of lambda by width (``runs/validation/lambda_grid.py``,
    committed in ``runs/validation/results/lambda_grid.json``); {} when it is not there."""
    study = validation_result("lambda_grid")
    return {r["W"]: r for r in study["rows"]} if study else {}


def lambda_grid_error(widths, lam, theta_deg: float, spacing: float) -> dict | None:
    """The grid error of the 1 d lambda of each width, |lambda - its Richardson limit| from
    the grid study of the same scenes (``runs/validation/lambda_grid.py``: 1, 0.5, 0.25 d,
    committed in ``runs/validation/results/lambda_grid.json``), with the limits; None when the
    study is of other scenes or its 1 d values are not these (another version's numbers)."""
    rows = lambda_grid_rows()
    if spacing != 1.0 or theta_deg != 24.0 or any(w not in rows for w in widths):
        return None
    ours = np.array(lam, float)
    theirs = np.array([rows[w]["1"]["lambda"] for w in widths])
    if not np.allclose(ours, theirs, rtol=1e-6):
        return None
    limits = np.array([rows[w]["richardson"]["limit"] for w in widths])
    return {"source": "runs/validation/results/lambda_grid.json", "limit": limits.tolist(),
            "abs": np.abs(ours - limits).tolist()}


def lambda_point_error(rows, W: float, H: float, spacing: float) -> dict | None:
    """The grid error of lambda at the one angle of a sweep that the grid study solved
    (``runs/validation/results/lambda_grid.json``: W, H = max(60, W), 24 deg, 1, 0.5 and
    0.25 d): |lambda - its Richardson limit| there, with the study's order; None when the
    study has no such scene or its value is not this sweep's (another version's numbers)."""
    if H != max(60.0, W):
        return None
    study = lambda_grid_rows().get(W)
    point = next((r for r in rows if r["theta_deg"] == 24.0 and r["lambda"]), None)
    level = (study or {}).get(f"{spacing:g}")
    if point is None or level is None or not np.isclose(point["lambda"], level["lambda"],
                                                        rtol=1e-6):
        return None
    ri = study["richardson"]
    return {"source": "runs/validation/results/lambda_grid.json", "theta_deg": 24.0,
            "Q_prime": point["Q_prime"], "lambda": point["lambda"], "limit": ri["limit"],
            "abs": abs(point["lambda"] - ri["limit"]), "order": ri["order"],
            "order_source": ri["order_source"]}


def record_fig45(c: dict) -> dict:
    rows, deep, wide = c["sweep_w19"], c["sweep_w19_H60"], c["sweep_w142"]
    loc19, loc142 = c["local"]["19"], c["local"]["142"]
    lam = np.array([r["lambda"] for r in deep if r["lambda"]])
    corr19, corr142 = corrected_local_sweep(loc19), corrected_local_sweep(loc142)
    return {"sweep_w19": rows, "sweep_w19_H60": deep, "sweep_w142": wide,
            "sweep_local_w19": dict(loc19), "sweep_local_w142": dict(loc142),
            "sweep_local_w19_corrected": corr19, "sweep_local_w142_corrected": corr142,
            "local_correction_check": local_correction_check(corr19, 19.0),
            "fig4_collapse": collapse(rows, wide),
            "fig4_ngf_bars_w19": ngf_bars(rows),
            "fig4_collapse_local": collapse(loc19["rows"], loc142["rows"]),
            "lambda_vs_Q_W19_H60": {"mean": float(lam.mean()),
                                    "relative_spread": float((lam.max() - lam.min()) / lam.mean()),
                                    "grid_error": lambda_point_error(deep, 19.0, 60.0, 0.5)},
            "lambda_vs_W": record_lambda_vs_W(c["lambda_vs_W"]),
            "lambda_vs_W_rows": c["lambda_vs_W"]["rows"]}     # json_ready drops the profiles


RECORDS = {"fig2": record_fig2, "fig3": record_fig3, "fig45": record_fig45}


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
