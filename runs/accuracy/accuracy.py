"""What accuracy costs: a ladder of grid spacings and of nonlinear tolerances.

    python runs/accuracy/accuracy.py [--case w19|w142] [--timeout 1800] [--replot]

Case ``w19``: the paper scene W = 19, H = 20, theta = 28.0 deg (``runs/paper/fig2_theta28.0``)
at spacings 1.9 x 2, 1, 0.5, 0.25, 0.125, 0.0625 d, and at the paper's 0.125 d with
``pointwise_rtol`` 1e-3 ... 1e-9. Case ``w142``: ``runs/paper/fig3_w142_theta23.7`` at 1, 2/3, 0.5,
0.4, 1/3 and 0.25 d (the spacings 2/k that divide both W and H; 2 d is coarser than twice the
non-local length and does not converge), tolerances at the paper's 0.5 d.

Each level is one ``ngfpetsc run`` process. Errors are taken against the finest level:

* Q*, v_max, lambda: relative;
* v_wall(z) (x = 1 d): the max-norm over the surface layer z <= 5 d relative to v_wall(0),
  and the max relative error over the creeping tail (the lambda fit window of the finest
  level), the reference interpolated in ln v to the level's nodes;
* the observed order of Q*, v_max and lambda from *successive differences* of three
  consecutive levels (no reference needed: the finest level's own error does not bias it),
  the p with (h_1^p - h_2^p) / (h_2^p - h_3^p) = (q_1 - q_2) / (q_2 - q_3), listed at the
  finest of the three (``order_Q_star`` ...), and the Richardson limit of Q* from the two finest
  levels with the last observed order (``err_Q_star_richardson``; the design order 2 only
  when the observed one is outside 0.5 to 4);
* ``order_v_wall_tail``: the order of the tail error against the finest level.

Writes ``runs/accuracy/results/<case>.json``, ``<case>.md`` and ``<case>.png`` (relative and
absolute errors against solve time, one curve per quantity, the grid levels joined in spacing
order and labelled with their spacing), each atomically, and copies the png over
``docs/figures/accuracy_<case>.png``. ``--replot`` derives the orders and the Richardson
column again from ``<case>.json`` and redraws the tables and the png, without solving.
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
CASES = {
    "w19": (ROOT / "runs/paper/fig2_theta28.0.toml",
            [[1.9, 2.0], 1.0, 0.5, 0.25, 0.125, 0.0625], 0.125),
    # spacings dividing both W = 142 and H = 140 (2 / k); 2 d is coarser than 2 A d and fails
    "w142": (ROOT / "runs/paper/fig3_w142_theta23.7.toml", [1.0, 2 / 3, 0.5, 0.4, 1 / 3, 0.25],
             0.5),
}
TOLERANCES = [1e-3, 1e-5, 1e-7, 1e-9]


def run_level(scene: Path, spacing, rtol: float, out: Path, timeout: float) -> dict:
    from ngfpetsc.studies import run_cli
    r = run_cli(["run", scene, "--no-plot", "-ngf_quiet",
                 "--set", f"geometry.spacing={json.dumps(spacing)}",
                 "--set", f"solver.pointwise_rtol={rtol}"], out, timeout=timeout)
    if r.summary is None:
        return {"spacing": spacing, "rtol": rtol, "converged": False,
                "reason": "timeout" if r.exit is None else "no summary"}
    s, wall = r.summary, r.seconds
    row = {"spacing": spacing, "rtol": rtol, "converged": s["solver"]["converged"],
           "reason": s["solver"]["reason"], "dofs": s["solver"]["dofs"],
           "newton": s["solver"]["snes_its_total"], "ksp": s["solver"]["ksp_its_total"],
           "solve_s": s["solver"]["wall_time_s"], "process_s": round(wall, 2),
           "peak_rss_mb": s["solver"].get("peak_rss_mb_per_rank"),
           "Q_star": s["Q_star"], "v_max": s["v_max"], "lambda": s["lambda"],
           "lambda_window": s.get("lambda_window")}
    if row["converged"]:
        import h5py
        with h5py.File(out / "fields.h5", "r") as f:
            row["_z"] = f["profiles/z"][...]
            row["_v_wall"] = f["profiles/v_wall"][...]
    return row


def errors(rows: list[dict], ref: dict):
    z_ref, v_ref = ref["_z"], ref["_v_wall"]
    win = ref.get("lambda_window") or [5.0, 17.0]
    for r in rows:
        if not r.get("converged"):
            continue
        for q in ("Q_star", "v_max", "lambda"):
            if r.get(q) is not None and ref.get(q):
                r[f"err_{q}"] = abs(r[q] / ref[q] - 1.0)
        z, v = r["_z"], r["_v_wall"]
        pos = v_ref > 0
        lv = np.interp(z, z_ref[pos], np.log(v_ref[pos]))
        surf = z <= 5.0
        r["err_v_wall_surface"] = float(np.max(np.abs(v[surf] - np.exp(lv[surf]))) / v_ref[0])
        tail = (z >= win[0]) & (z <= win[1]) & (v > 0)
        if tail.any():
            r["err_v_wall_tail"] = float(np.max(np.abs(v[tail] / np.exp(lv[tail]) - 1.0)))


def successive_order(h: list[float], q: list[float]) -> float | None:
    """Observed order p from three levels h_1 > h_2 > h_3 (any ratios): the root of
    (h_1^p - h_2^p) / (h_2^p - h_3^p) = (q_1 - q_2) / (q_2 - q_3) in [0.05, 8] (bisection);
    None when the differences change sign or no root lies there (not in the asymptotic range).

    >>> round(successive_order([1.0, 0.5, 0.25], [1 + 1.0, 1 + 0.25, 1 + 0.0625]), 6)
    2.0
    """
    d1, d2 = q[0] - q[1], q[1] - q[2]
    if d1 == 0 or d2 == 0 or (d1 > 0) != (d2 > 0):
        return None
    target = math.log(d1 / d2)

    def f(p):
        return math.log((h[0]**p - h[1]**p) / (h[1]**p - h[2]**p)) - target
    lo, hi = 0.05, 8.0
    if f(lo) * f(hi) > 0:
        return None
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(lo) * f(mid) > 0 else (lo, mid)
    return 0.5 * (lo + hi)


def derive(rows: list[dict]):
    """Successive-difference orders, the Richardson limit of Q* with the last observed order,
    and the order of the tail error against the finest level (in place)."""
    fine = [r for r in rows if r.get("converged") and not isinstance(r["spacing"], list)]
    h = [float(r["spacing"]) for r in fine]
    for k in range(2, len(fine)):
        for key in ("Q_star", "v_max", "lambda"):
            q = [fine[j].get(key) for j in (k - 2, k - 1, k)]
            if None not in q:
                fine[k][f"order_{key}"] = successive_order(h[k - 2:k + 1], q)
    if len(fine) >= 2:
        p = fine[-1].get("order_Q_star")
        p = p if p is not None and 0.5 < p < 4 else 2.0
        q1, q2 = fine[-2]["Q_star"], fine[-1]["Q_star"]
        q_rich = q2 + (q2 - q1) / ((h[-2] / h[-1])**p - 1.0)
        for r in rows:
            if r.get("converged"):
                r["err_Q_star_richardson"] = abs(r["Q_star"] / q_rich - 1.0)
                r["richardson_order"] = p
    conv = [r for r in rows if r.get("err_v_wall_tail") is not None]
    for a_, b_ in zip(conv, conv[1:]):
        ea, eb = a_["err_v_wall_tail"], b_["err_v_wall_tail"]
        ha, hb = (max(np.atleast_1d(r["spacing"])) for r in (a_, b_))
        if ea and eb and ha != hb:
            b_["order_v_wall_tail"] = math.log(ea / eb) / math.log(ha / hb)


def markdown(rows: list[dict], title: str) -> str:
    cols = ["spacing", "rtol", "dofs", "converged", "newton", "solve_s", "peak_rss_mb", "Q_star",
            "err_Q_star", "err_Q_star_richardson", "err_v_max", "err_lambda", "err_v_wall_surface",
            "err_v_wall_tail",
            "order_Q_star", "order_v_max", "order_lambda", "order_v_wall_tail"]
    out = f"### {title}\n\n| " + " | ".join(cols) + " |\n|" + "---|" * len(cols) + "\n"
    for r in rows:
        cells = []
        for c in cols:
            x = r.get(c)
            digits = 10 if c == "Q_star" else 3     # Q* to the digits its errors are read from
            cells.append("" if x is None else (f"{x:.{digits}g}" if isinstance(x, float)
                                               else str(x)))
        out += "| " + " | ".join(cells) + " |\n"
    return out


def answer(rows: list[dict]) -> str:
    """For 1 %, 0.1 %, 0.01 % on Q* and on the tail: the coarsest level that reaches it."""
    lines = ["| target | Q* (Richardson reference): spacing, time | tail (finest-grid reference): "
             "spacing, time |", "|---|---|---|"]
    for tol in (1e-2, 1e-3, 1e-4):
        cells = []
        for key in ("err_Q_star_richardson", "err_v_wall_tail"):
            ok = [r for r in rows if r.get(key) is not None and r[key] <= tol]
            best = min(ok, key=lambda r: r["solve_s"]) if ok else None
            cells.append(f"{best['spacing']:.3g}, {best['solve_s']:.1f} s" if best
                         else "not reached")
        lines.append(f"| {tol:.0e} | {cells[0]} | {cells[1]} |")
    return "\n".join(lines) + "\n"


def spacing_label(sp) -> str:
    """'1.9x2', '2/3', '0.5' for the spacing of a level (in d)."""
    if isinstance(sp, list):
        return "\u00d7".join(f"{v:g}" for v in sp)
    thirds = 3.0 * sp
    if abs(thirds - round(thirds)) < 1e-9 and round(thirds) % 3:
        return f"{round(thirds)}/3"
    return f"{sp:g}"


RELATIVE = (("err_Q_star", r"$|\Delta Q^*|/Q^*$", "o", "-"),
            ("err_Q_star_richardson", r"$|\Delta Q^*|/Q^*$ (Richardson reference)", "o", ":"),
            ("err_v_max", r"$|\Delta v_{\max}|/v_{\max}$", "s", "--"),
            ("err_lambda", r"$|\Delta\lambda|/\lambda$", "^", "-."),
            ("err_v_wall_tail", r"creeping tail: max $|\Delta v_{\rm wall}|/v_{\rm wall}$",
             "D", "-"))
ABSOLUTE = (("Q_star", r"$|\Delta Q^*|$", "o", "-"),
            ("v_max", r"$|\Delta v_{\max}|/\sqrt{Gd}$", "s", "--"),
            ("lambda", r"$|\Delta\lambda|/d$", "^", "-."),
            ("err_v_wall_surface",
             r"surface layer $z \leq 5d$: max $|\Delta v_{\rm wall}|/v_{\rm wall}(0)$",
             "D", "-"))


def absolute_errors(rows: list[dict]) -> dict:
    """|q - q_ref| of Q*, v_max and lambda against the finest converged level (key -> list
    parallel to rows, None where not available)."""
    ref = next((r for r in reversed(rows) if r.get("converged") and r.get("err_Q_star") is None),
               None)
    out = {}
    for q in ("Q_star", "v_max", "lambda"):
        out[q] = [abs(r[q] - ref[q]) if ref and r is not ref and r.get("converged")
                  and r.get(q) is not None and ref.get(q) is not None else None for r in rows]
    return out


def error_panel(ax, rows: list[dict], series, values, ylabel: str):
    """Errors against solve time, the levels joined in spacing order (coarse to fine), each
    level labelled once with its spacing (above its highest point, or below its lowest when a
    level of almost the same solve time would share the place)."""
    top = None
    for key, label, marker, ls in series:
        pts = [(r["solve_s"], values(key, k)) for k, r in enumerate(rows)]
        pts = [(t, e) for t, e in pts if e]
        if not pts:
            continue
        ax.loglog(*zip(*pts), marker=marker, ls=ls, ms=4, mfc="white", label=label)
    times = np.log10([r["solve_s"] for r in rows])
    for k, r in enumerate(rows):        # label each level once, above its highest point
        es = [values(key, k) for key, *_ in series]
        es = [e for e in es if e]
        if es:
            # a level with a slower one at almost the same time: below its lowest point
            crowded = np.any((times > times[k]) & (times - times[k] < 0.06))
            ax.annotate(spacing_label(r["spacing"]) + " d",
                        (r["solve_s"], min(es) if crowded else max(es)),
                        xytext=(-2, -5) if crowded else (3, 4), textcoords="offset points",
                        ha="right" if crowded else "left", va="top" if crowded else "baseline",
                        fontsize=7, color="0.3")
            top = max(top or 0.0, max(es))
    t = [r["solve_s"] for r in rows]
    ax.set_xlim(min(t) / 1.8, max(t) * 3.0)      # room for the labels
    ax.set_xlabel("solve time [s]")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="major", alpha=0.25)
    if top:
        ax.set_ylim(top=top * 12)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2,
              frameon=False, columnspacing=1.0)


def h_panel(ax, rows: list[dict], series, values, ylabel: str):
    """Errors against the spacing h (the larger of dx, dz), log-log, with h^1.5 and h^2 guides
    through the finest point of the first series (the orders the scheme has: 1.5 with the
    nodal sqrt(P) of the source, 2 with its cell mean)."""
    hs = [float(max(np.atleast_1d(r["spacing"]))) for r in rows]
    anchor = None
    for key, label, marker, ls in series:
        pts = [(h, values(key, k)) for k, h in enumerate(hs)]
        pts = [(h, e) for h, e in pts if e]
        if not pts:
            continue
        ax.loglog(*zip(*pts), marker=marker, ls=ls, ms=4, mfc="white", label=label)
        anchor = anchor or min(pts)
    if anchor:
        h0, e0 = anchor
        hh = np.array([min(hs), max(hs)])
        for p, ls in ((1.5, (0, (4, 2))), (2.0, (0, (1, 1.5)))):
            ax.loglog(hh, e0 * (hh / h0) ** p, color="0.55", lw=0.8, ls=ls,
                      label=rf"$\propto h^{{{p:g}}}$")
    ax.set_xlabel(r"$h/d$ (the larger spacing)")
    ax.set_ylabel(ylabel)
    ax.grid(True, which="major", alpha=0.25)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2,
              frameon=False, columnspacing=1.0)


def plot(rows: list[dict], path: Path, title: str):
    """Three panels: the relative errors (Q*, v_max, lambda, the creeping tail of v_wall)
    against the spacing h with h^1.5 and h^2 guides, the same against solve time (what
    accuracy costs), and the absolute ones (Q*, v_max, lambda in their units, the surface
    layer of v_wall in units of v_wall(0)) against solve time; each against the finest level,
    the levels joined in spacing order."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = sorted((r for r in rows if r.get("converged")),
                  key=lambda r: -max(np.atleast_1d(r["spacing"])))
    absolute = absolute_errors(rows)

    def rel(key, k):
        return rows[k].get(key)

    def ab(key, k):
        return absolute[key][k] if key in absolute else rows[k].get(key)

    from ngfpetsc.plotting import STYLE, panel_letter
    with plt.rc_context(STYLE):
        fig, ax = plt.subplots(1, 3, figsize=(12.0, 3.6), gridspec_kw={"wspace": 0.28})
        h_panel(ax[0], rows, RELATIVE, rel, "relative error")
        error_panel(ax[1], rows, RELATIVE, rel, "relative error")
        error_panel(ax[2], rows, ABSOLUTE, ab, "absolute error")
        for a, letter in zip(ax, "abc"):
            panel_letter(a, letter)
        fig.suptitle(title, fontsize=9)
        from ngfpetsc.output import atomic_path
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=160, format="png", bbox_inches="tight", pad_inches=0.04)
        plt.close(fig)


def plot_title(case: str, rows: list[dict]) -> str:
    scene = CASES[case][0]
    from ngfpetsc.scene import load_scene
    sc = load_scene(scene)
    ref = next((r for r in reversed(rows) if r.get("converged")), {})
    return (f"W = {sc.geometry.W:g} d, H = {sc.geometry.H:g} d, theta = {sc.theta_deg:g} deg "
            f"({scene.stem}); errors against the finest grid "
            f"({spacing_label(ref.get('spacing'))} d), "
            "pointwise_rtol 1e-9")


def publish(case: str, out: Path):
    """Copy the plot over docs/figures/accuracy_<case>.png (what docs/accuracy.md shows)."""
    import shutil
    from ngfpetsc.output import atomic_path
    dest = ROOT / "docs" / "figures" / f"accuracy_{case}.png"
    with atomic_path(dest) as tmp:
        shutil.copyfile(out / f"{case}.png", tmp)


def tables(case: str, grid_rows: list[dict], tol_rows: list[dict]) -> str:
    paper = CASES[case][2]
    return (markdown(grid_rows, "grid ladder (pointwise_rtol 1e-9)") + "\n"
            + markdown(tol_rows, f"tolerance ladder at {paper} d (reference: rtol 1e-9)") + "\n"
            + "### cheapest level for a target error\n\n" + answer(grid_rows))


def replot(case: str, out: Path):
    """Derive the orders again from <case>.json, rewrite it, the tables and the png (no
    solve), and publish the png."""
    from ngfpetsc.output import write_text_atomic   # (it imports PETSc: not at module level)
    data = json.loads((out / f"{case}.json").read_text())
    rows = data["grids"]
    for r in rows:
        for k in [k for k in r if k.startswith("order_") or k == "richardson_order"]:
            del r[k]
    derive(rows)
    write_text_atomic(out / f"{case}.json", json.dumps(data, indent=2) + "\n")
    write_text_atomic(out / f"{case}.md", tables(case, rows, data["tolerances"]))
    plot(rows, out / f"{case}.png", plot_title(case, rows))
    publish(case, out)
    print(f"replotted {out / (case + '.png')} and docs/figures/accuracy_{case}.png")


def main():
    from ngfpetsc.output import write_text_atomic   # (it imports PETSc: not at module level)
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", choices=sorted(CASES), default="w19")
    ap.add_argument("--timeout", type=float, default=1800.0)
    ap.add_argument("--out", default=str(ROOT / "runs" / "accuracy" / "results"))
    ap.add_argument("--replot", action="store_true",
                    help="redraw <case>.png from <case>.json without solving")
    a = ap.parse_args()
    scene, spacings, paper = CASES[a.case]
    out = Path(a.out)
    if a.replot:
        return replot(a.case, out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    grid_rows = []
    for k, sp in enumerate(spacings):
        r = run_level(scene, sp, 1e-9, out / a.case / f"grid_{k}", a.timeout)
        grid_rows.append(r)
        print(f"[grid {k + 1}/{len(spacings)}] spacing {sp}: "
              f"{'ok' if r.get('converged') else r.get('reason')} "
              f"{r.get('solve_s', math.nan):.2f} s Q* = {r.get('Q_star')}", flush=True)
    tol_rows = []
    for k, tol in enumerate(TOLERANCES):
        r = run_level(scene, paper, tol, out / a.case / f"tol_{k}", a.timeout)
        tol_rows.append(r)
        print(f"[tolerance {k + 1}/{len(TOLERANCES)}] rtol {tol:g}: "
              f"{'ok' if r.get('converged') else r.get('reason')} "
              f"{r.get('solve_s', math.nan):.2f} s", flush=True)
    ref = next((r for r in reversed(grid_rows) if r.get("converged")), None)
    if ref is None:
        sys.exit("no level converged")
    errors(grid_rows[:-1] if ref is grid_rows[-1] else grid_rows, ref)
    errors(tol_rows, next((r for r in reversed(tol_rows) if r.get("converged")), ref))
    derive(grid_rows)
    strip = lambda rows: [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]  # noqa: E731
    title = plot_title(a.case, grid_rows)
    write_text_atomic(out / f"{a.case}.json",
                 json.dumps({"grids": strip(grid_rows), "tolerances": strip(tol_rows)},
                            indent=2) + "\n")
    md = tables(a.case, grid_rows, tol_rows)
    write_text_atomic(out / f"{a.case}.md", md)
    plot(grid_rows, out / f"{a.case}.png", title)
    publish(a.case, out)
    print(md)
    print(f"done in {time.perf_counter() - t0:.0f} s -> {out / (a.case + '.md')}")


if __name__ == "__main__":
    main()
