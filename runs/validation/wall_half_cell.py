"""The wall's half cell: three schemes side by side on the paper scene and near onset.

    python runs/validation/wall_half_cell.py      # about 1 minute

``solver.wall_stress_ratio`` (docs/numerics.md, "The wall's half cell"):

* ``traction`` (the default): mu_x at a sliding wall node from the wall law (mu_w), the half
  cell's relaxation and source at the node;
* ``traction_centroid``: the same mu_x, the half cell's relaxation and source at its centroid
  x = dx/4 (measured, not the default);
* ``one_sided``: mu_x at a wall node from the one-sided difference, the half cell at the node
  (the scheme before the wall's traction ratio).

Scenes: the paper scene W = 19, H = 20, 28 deg on 0.5 ... 0.0625 d, and a slow flow near onset,
W = 10, H = 20, 22 deg (tan(theta) 6 % above mu_s, Q* about 0.02) on 1 ... 0.0625 d. For each
scheme: Q*, its successive orders, and its error against a reference: the paper scene's
Richardson limit 11.534340 (order_study.md's 1/32 and 1/64 d levels), near onset the
Richardson limit of the default scheme's two finest levels with their observed order (an
estimate: each scheme's own limit may differ from it by about its finest level's error).

Writes ``runs/validation/results/wall_half_cell.{json,md}``.
"""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

from ngfpetsc.error_estimate import richardson
from ngfpetsc.studies import run_cli
from results_io import run, write_results

SCHEMES = ("traction", "traction_centroid", "one_sided")
SCENES = {
    "paper W = 19, 28 deg": ([], [0.5, 0.25, 0.125, 0.0625]),
    "near onset W = 10, 22 deg": (["geometry.W=10", "control.theta_deg=22.0"],
                                  [1.0, 0.5, 0.25, 0.125, 0.0625]),
}
PAPER_LIMIT = 11.534340


def solve(sets: list[str], h: float, scheme: str) -> dict:
    """Q* and the Newton count of one level (its own process, the command line)."""
    args = ["run", "runs/paper/fig2_theta28.0.toml", "--no-plot", "-ngf_quiet",
            "--set", f"geometry.spacing={h}", "--set", f"solver.wall_stress_ratio={scheme}"]
    for s in sets:
        args += ["--set", s]
    with tempfile.TemporaryDirectory() as tmp:
        r = run_cli(args, Path(tmp) / "o")
    if r.exit != 0 or r.summary is None:
        return {"spacing": h, "converged": False, "reason": r.stderr.strip()[-300:]}
    return {"spacing": h, "converged": True, "Q_star": r.summary["Q_star"],
            "newton": r.summary["solver"]["snes_its_total"]}


def orders(q: list[float]) -> list:
    d = [a - b for a, b in zip(q, q[1:])]
    return [math.log2(abs(a / b)) if b != 0 and a * b > 0 else None for a, b in zip(d, d[1:])]


def richardson_limit(q: list[float]) -> float:
    """The two finest levels' limit with the three finest's observed order, else 2
    (``ngfpetsc.error_estimate.richardson``; ``q`` coarse to fine)."""
    return richardson(q[::-1][:3], 2.0)["limit"]


def main():
    data, md = {}, ["# The wall's half cell: three schemes side by side\n",
                    "`python runs/validation/wall_half_cell.py` (docs/numerics.md, \"The wall's "
                    "half cell\"). Errors relative to the reference named in each table.\n"]
    for name, (sets, hs) in SCENES.items():
        rows = {sc: [solve(sets, h, sc) for h in hs] for sc in SCHEMES}
        ok = all(r["converged"] for sc in SCHEMES for r in rows[sc])
        if name.startswith("paper"):
            ref, ref_name = PAPER_LIMIT, "the order study's Richardson limit 11.534340"
        else:
            ref = richardson_limit([r["Q_star"] for r in rows["traction"]]) if ok else None
            ref_name = f"the default scheme's Richardson limit {ref:.7f}" if ref else "none"
        data[name] = {"sets": sets, "reference": ref, "levels": rows}
        md += [f"## {name} (reference: {ref_name})\n",
               "| spacing | " + " | ".join(f"{sc}: Q*, error, Newton" for sc in SCHEMES) + " |",
               "|---|" + "---|" * len(SCHEMES)]
        for k, h in enumerate(hs):
            cells = []
            for sc in SCHEMES:
                r = rows[sc][k]
                if not r["converged"]:
                    cells.append("failed")
                    continue
                err = f"{(r['Q_star'] - ref) / ref:+.2e}" if ref else ""
                cells.append(f"{r['Q_star']:.7f}, {err}, {r['newton']}")
            md.append(f"| {h:g} | " + " | ".join(cells) + " |")
        md.append("")
        md.append("| scheme | successive orders of Q* |")
        md.append("|---|---|")
        for sc in SCHEMES:
            q = [r["Q_star"] for r in rows[sc] if r["converged"]]
            md.append(f"| {sc} | " + ", ".join("n/a" if p is None else f"{p:.2f}"
                                             for p in orders(q)) + " |")
        md.append("")
    write_results("wall_half_cell", data, "\n".join(md) + "\n")


if __name__ == "__main__":
    run(main)
