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

Experiments on the paper scene (``--no-experiments`` skips them; ``order_experiments.py``: each
changes one part of the scheme through the scene or ``HeapFlowProblem``'s ``replace_terms``):

* E0: the wall v rows' DWR share of the x ladder split into the half-cell's z faces, its x face
  and the rest;
* E1: sqrt(P) in the fluidity source S(mu, P) taken at the node (the midpoint rule,
  ``solver.source_sqrt_P = "node"``) instead of the scheme's exact
  control-volume mean; D = Q*(scheme) - Q*(E1) isolates the midpoint rule's error at the free
  surface (about -0.0218 h^1.5). The study of the scheme with the nodal value as the scheme is
  ``results/order_study_node_sqrtP.{md,json}`` (measured before the cell mean was adopted);
* E2: a quadratic face fluidity on the wall x faces (``shear_flux_wall_face_g``);
* E3: mu_x at every wall node from the one-sided difference
  (``solver.wall_stress_ratio = "one_sided"``, the scheme before the wall's traction ratio).

The jobs: ``order_solves`` (scenes, ladders, one level's solve), ``order_analysis`` (two levels
compared, orders, partitions, DWR), ``order_experiments`` (E0-E3), ``order_report`` (markdown).
Writes ``runs/accuracy/results/order_study.json`` and ``order_study.md`` (atomically) and
prints the markdown.
"""
from __future__ import annotations

import argparse
import gc
import json
import time
from pathlib import Path

from ngfpetsc.output import write_text_atomic

from order_analysis import add_orders, additivity, compare
from order_experiments import run_experiments
from order_report import md_additivity, md_dwr, md_ladder, md_regions
from order_solves import DWR_MIN_H, RTOL, ROOT, VARIANTS, solve_ladder, strip


def solve_ladders(name: str, ov: dict, ladders: dict) -> dict:
    """Every ladder of one variant, each up to its first failed level."""
    return {ladder: solve_ladder(ov, ladder, hs, name) for ladder, hs in ladders.items()}


def stick_depth(levels: dict):
    """The stick-slip depth of the finest converged level of any ladder (None: none)."""
    finest = [lv for lad in levels.values() for lv in lad if lv.get("converged")]
    if not finest:
        return None
    return min(finest, key=lambda lv: lv["spacing"][0] * lv["spacing"][1]).get("stick_from_depth")


def compare_ladders(levels: dict, z_stick) -> dict:
    """Each ladder's successive converged levels compared (``order_analysis.compare``), with
    their orders; the DWR attribution for coarse spacings down to ``DWR_MIN_H``."""
    pairs_all = {}
    for ladder, lvs in levels.items():
        ok = [lv for lv in lvs if lv.get("converged")]
        pairs = [compare(c, f, z_stick, with_dwr=min(c["spacing"]) >= DWR_MIN_H
                         and min(f["spacing"]) >= DWR_MIN_H / 2)
                 for c, f in zip(ok, ok[1:])]
        add_orders(pairs)
        pairs_all[ladder] = pairs
    return pairs_all


def variant_markdown(name: str, desc: str, levels: dict, pairs_all: dict, add_rows) -> str:
    md = [f"## {name}: {desc}\n"]
    for ladder in levels:
        md.append(md_ladder(name, ladder, levels[ladder], pairs_all[ladder]))
    add_md = md_additivity(add_rows)
    if add_md:
        md.append(f"#### {name}: the iso differences as the sum of the x and z parts\n\n"
                  "E_x(h) = Q(h, 0.5) - Q(0.5, 0.5), E_z(h) = Q(0.5, h) - Q(0.5, 0.5), "
                  "mixed = Q(h, h) - Q(h, 0.5) - Q(0.5, h) + Q(0.5, 0.5).\n\n" + add_md + "\n")
    for ladder in levels:
        md.append(md_regions(name, ladder, pairs_all[ladder]))
        md.append(md_dwr(name, ladder, pairs_all[ladder]))
    return "\n".join(md)


def run_variant(name: str, ov: dict, ladders: dict, desc: str, experiments: bool,
                results: dict) -> list[str]:
    """Solve, compare and report one variant into ``results``; returns its markdown parts."""
    t_var = time.perf_counter()
    levels = solve_ladders(name, ov, ladders)
    z_stick = stick_depth(levels)
    pairs_all = compare_ladders(levels, z_stick)
    add_rows = additivity(levels)
    results[name] = {"description": desc, "overrides": ov, "z_stick": z_stick,
                     "levels": strip(levels), "pairs": strip(pairs_all),
                     "additivity": add_rows, "time_s": round(time.perf_counter() - t_var, 1)}
    md = [variant_markdown(name, desc, levels, pairs_all, add_rows)]
    if experiments:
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
    return md


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-finest", action="store_true",
                    help="leave 0.015625 d out of the paper scene's iso ladder (130 s, 5.5 GB)")
    ap.add_argument("--quick", action="store_true", help="paper scene and frictionless column only")
    ap.add_argument("--no-experiments", action="store_true", help="skip the experiments E0-E3")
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
        md += run_variant(name, ov, ladders, desc,
                          name == "paper" and not a.no_experiments, results)
    total = time.perf_counter() - t_start
    md.append(f"\nTotal run time {total:.0f} s.\n")
    text = "\n".join(md)
    write_text_atomic(out_dir / "order_study.json",
                 json.dumps({"rtol": RTOL, "total_s": round(total, 1), "variants": results},
                            indent=1, default=float) + "\n")
    write_text_atomic(out_dir / "order_study.md", text)
    print(text)
    print(f"done in {total:.0f} s -> {out_dir.name}/order_study.md")


if __name__ == "__main__":
    main()
