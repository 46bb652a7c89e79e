"""The markdown tables of the order study (``order_study.py``): each ladder's levels and orders,
where the differences come from (regions, DWR), the additivity of the x and z errors, and the
experiments."""
from __future__ import annotations

import json

from order_analysis import order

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


def md_additivity(rows: list[dict]) -> str:
    """The table of :func:`order_analysis.additivity`'s rows ("" with fewer than two)."""
    if len(rows) < 2:
        return ""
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
    return out




def md_e0(split: list[dict]) -> str:
    """Experiment E0's table (``order_experiments.wall_row_split``)."""
    if not split:
        return ""
    bands = list(split[0]["dwr_wall_v_rows"].keys())
    parts = ["total", "z faces", "x face", "remainder"]
    cols = ["dx -> dx/2"] + [f"{b}: {k}" for b in bands for k in parts]
    md = ["#### E0 (diagnostic): the wall v rows' share of the x-ladder solution part, by "
          "term (dz = 0.5; order in brackets)\n\n| " + " | ".join(cols) + " |\n|"
          + "---|" * len(cols) + "\n"]
    for k, r in enumerate(split):
        cells = [f"{r['h'][0]} -> {r['h'][0] / 2}"]
        for b in bands:
            for t in parts:
                val = r["dwr_wall_v_rows"][b][t]
                prev = split[k - 1]["dwr_wall_v_rows"][b][t] if k else None
                cells.append(f"{val:+.2e}{_p(order(prev, val) if prev is not None else None)}")
        md.append("| " + " | ".join(cells) + " |\n")
    return "".join(md) + "\n"


def md_experiment_header(tag: str, title: str, change: str) -> str:
    return (f"#### {tag}: {title} (EXPERIMENT: {change})\n\n"
            "D = Q*(scheme) - Q*(experiment) at the same spacing, p_D its order from "
            "successive levels; p_Q the experiment's own successive-difference order.\n\n"
            "| variant | ladder | spacing | Q* scheme | Q* experiment | D | p_D | "
            "dQ experiment | p_Q experiment | v_max experiment |\n"
            "|---|---|---|---|---|---|---|---|---|---|\n")


def md_experiment_row(var: str, ladder: str, r: dict) -> str:
    q = r.get("Q_star") if r["converged"] else None
    return (f"| {var} | {ladder} | {json.dumps(r['spacing'])} | {f3(r['Q_scheme'], '.9f')} | "
            f"{f3(q, '.9f')} | {f3(r['D'], '+.3e')} | {f3(r['p_D'], '.2f')} | "
            f"{f3(r['dQ'], '+.3e')} | {f3(r['p_Q'], '.2f')} | "
            f"{f3(r.get('v_max'), '.7f')} |\n")
