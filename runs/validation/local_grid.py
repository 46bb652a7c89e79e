"""The local rheology's grid error on the Fig. 2 scenes, next to its regularisation error.

    python runs/validation/local_grid.py [--spacings 0.5,0.25,0.125]

W = 19, H = 20, mu_w = 0.32, the local law (A = 0) with ``local_eps`` = 1e-4 at 26.1 and
28.0 deg, on a ladder of spacings. Reported per angle: Q* and v_max per level, successive
differences, observed orders p = log2(d_k / d_(k+1)), the Richardson limit with the last
observed order, and the grid error of each level against it (relative). The regularisation
error at eps = 1e-4 is O(eps^2); ``runs/paper/local_eps.py`` measures it.

Writes ``runs/validation/results/local_grid.{json,md}``.
"""
from __future__ import annotations

import argparse
import json
import math

from results_io import ROOT, run, write_results  # noqa: E402

ANGLES = ("26.1", "28.0")


def ladder(values: list[float], spacings: list[float]) -> dict:
    """Successive differences, observed orders and the Richardson limit. Where two successive
    differences change sign the values are not in their asymptotic range and no order or
    limit follows from them (an earlier version reported 2.11 for v_max at 28 deg from
    -3.4e-3 and +7.9e-4): the order is None, and the last difference bounds the error."""
    d = [values[k] - values[k + 1] for k in range(len(values) - 1)]
    p = [math.log(abs(d[k] / d[k + 1])) / math.log(spacings[k] / spacings[k + 1])
         if d[k] * d[k + 1] > 0 else None for k in range(len(d) - 1)]
    out = {"values": values, "differences": d, "observed_order": p}
    if p and p[-1] is None:
        return dict(out, order_used=None, richardson_limit=None, relative_error=None,
                    error_bound=abs(d[-1]) / abs(values[-1]))
    order = p[-1] if p and 0.3 < p[-1] < 4 else 2.0
    r = spacings[-2] / spacings[-1]
    limit = values[-1] + (values[-1] - values[-2]) / (r**order - 1)
    return dict(out, order_used=order, richardson_limit=limit,
                relative_error=[v / limit - 1 for v in values])


def markdown(res: dict) -> str:
    spacings = res["spacings"]
    lines = ["| theta | quantity | " + " | ".join(f"{s:g} d" for s in spacings)
             + " | observed orders | Richardson limit | error of 0.125 d |",
             "|---" * (len(spacings) + 5) + "|"]
    for angle, r in res["angles"].items():
        for q in ("Q_star", "v_max"):
            L = r[q]
            orders = ", ".join("n/a (the differences change sign)" if p is None else f"{p:.2f}"
                               for p in L["observed_order"])
            if L["richardson_limit"] is None:
                tail = f" | none | below {L['error_bound']:.2%} (the last difference) |"
            else:
                tail = f" | {L['richardson_limit']:.5f} | {L['relative_error'][-1]:.2%} |"
            lines.append(f"| {angle} | {q} | " + " | ".join(f"{v:.5f}" for v in L["values"])
                         + " | " + orders + tail)
    return ("Local rheology (A = 0, local_eps = 1e-4), W = 19, H = 20, mu_w = 0.32\n\n"
            + "\n".join(lines) + "\n")


def replot():
    """The ladders and the markdown again from the committed json (no solves)."""
    from results_io import OUT
    res = json.loads((OUT / "local_grid.json").read_text())
    for r in res["angles"].values():
        for q in ("Q_star", "v_max"):
            r[q] = ladder([lv[q] for lv in r["levels"]], res["spacings"])
    write_results("local_grid", res, markdown(res))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--spacings", default="0.5,0.25,0.125")
    ap.add_argument("--replot", action="store_true", help="tables from the json, no solves")
    a = ap.parse_args()
    if a.replot:
        return replot()
    spacings = [float(s) for s in a.spacings.split(",")]
    from ngfpetsc.scene import load_scene
    from ngfpetsc.studies import solve_and_collect
    res = {"spacings": spacings, "local_eps": 1e-4, "angles": {}}
    for angle in ANGLES:
        rows = []
        for sp in spacings:
            sc = load_scene(ROOT / "runs" / "paper" / f"fig2_theta{angle}.toml",
                            [f"geometry.spacing={sp}", "effects.rheology=local", "material.A=",
                             "effects.local_eps=1e-4"])
            r = solve_and_collect(sc)
            s = r.scalars
            rows.append({"spacing": sp, "Q_star": s["Q_star"], "v_max": s["v_max"],
                         "newton": int(r.solution.snes_its_total),
                         "solve_s": round(r.seconds, 1)})
            print(f"{angle} deg, {sp:g} d: {json.dumps(rows[-1])}", flush=True)
        res["angles"][angle] = {"levels": rows,
                                "Q_star": ladder([r["Q_star"] for r in rows], spacings),
                                "v_max": ladder([r["v_max"] for r in rows], spacings)}
    write_results("local_grid", res, markdown(res))


if __name__ == "__main__":
    run(main)
