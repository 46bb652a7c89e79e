"""The grid-error estimate of one run against the true error: the paper scene at 0.125 d.

    python runs/validation/error_bar.py

Solves ``runs/paper/fig2_theta28.0.toml`` (W = 19, H = 20, 28 deg, 0.125 d) with
``solver.error_estimate = true`` (Roache's grid-convergence index over 0.125, 0.25 and 0.5 d,
``ngfpetsc/error_estimate.py``) and sets each estimate beside the true error of the fine value,
against the Richardson limits of the order study's two finest levels (1/32 and 1/64 d, order 2,
``runs/accuracy/results/order_study.md``): Q* 11.534340, v_max 2.463783. Also reports the
Richardson extrapolation from the three levels with their observed order, and its error; and
the same with the one-sided difference at the walls (``solver.wall_stress_ratio = one_sided``).

Writes ``runs/validation/results/error_bar.{json,md}`` (docs/accuracy.md quotes it).
"""
from __future__ import annotations

import tempfile
from pathlib import Path

from results_io import run, write_results

LIMITS = {"Q_star": 11.534340, "v_max": 2.463783}
"""Richardson limits (order 2) of the 1/32 and 1/64 d levels of order_study.md."""


SCHEMES = {"traction": "the default scheme", "one_sided": "the one-sided difference at the "
            "walls (`solver.wall_stress_ratio = one_sided`, the scheme before it)"}


def estimate_against_truth(scheme: str) -> tuple[str, list[dict], dict]:
    """(the run's final estimate line, one row per quantity, the summary's estimate)."""
    from ngfpetsc.studies import run_cli
    with tempfile.TemporaryDirectory() as tmp:
        r = run_cli(["run", "runs/paper/fig2_theta28.0.toml", "--no-plot", "--error-estimate",
                     "-ngf_quiet", "--set", f"solver.wall_stress_ratio={scheme}"],
                    Path(tmp) / "o")
    if r.exit != 0 or r.summary is None:
        raise SystemExit(f"the run failed:\n{r.stderr}")
    s, est = r.summary, r.summary["error_estimate"]
    line = next(ln for ln in r.stdout.splitlines() if "grid error" in ln)
    rows = []
    for key, limit in LIMITS.items():
        e = est[key]       # its limit: the extrapolation with the order it used (observed)
        true = abs(s[key] - limit)
        rows.append({"quantity": key, "value": s[key], "estimate": e["abs"], "order": e["order"],
                     "order_source": e["order_source"], "true_error": true,
                     "estimate_over_true": e["abs"] / true, "richardson": e["limit"],
                     "richardson_error": e["limit"] - limit, "limit": limit})
    return line, rows, est


def main():
    md = ["# The grid-error estimate of the paper scene at 0.125 d against its true error\n",
          "`python runs/validation/error_bar.py`: W = 19, H = 20, 28 deg, "
          "`solver.error_estimate = true`. True errors against the Richardson limits of "
          "order_study.md's 1/32 and 1/64 d levels; the extrapolation uses the three levels' "
          "observed order.\n"]
    data = {}
    for scheme, title in SCHEMES.items():
        line, rows, est = estimate_against_truth(scheme)
        data[scheme] = {"line": line, "rows": rows, "error_estimate": est}
        md += [f"## {title}\n", f"```\n{line}\n```\n",
               "| quantity | value (0.125 d) | estimate | order | true error | estimate / true "
               "| extrapolated | its error |", "|---|---|---|---|---|---|---|---|"]
        md += [f"| {r['quantity']} | {r['value']:.7f} | {r['estimate']:.2e} | {r['order']:.2f} "
               f"({r['order_source']}) | {r['true_error']:.2e} | {r['estimate_over_true']:.2f} "
               f"| {r['richardson']:.7f} | {r['richardson_error']:+.1e} |" for r in rows]
        md.append("")
    write_results("error_bar", data, "\n".join(md) + "\n")


if __name__ == "__main__":
    run(main)
