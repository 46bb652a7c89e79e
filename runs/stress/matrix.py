"""Robustness matrix: run a list of hard scenes and tabulate how each one ends.

    python runs/stress/matrix.py [--quick] [--out runs/stress/results] [--options '-ngf_...']

For every case: converged or the reason, Newton iterations (all stages), wall time, min g,
max mu/mu_2, the wall complementarity residual, and Q*. Writes ``matrix.json`` and ``matrix.md``
(both atomically) and prints one line per case as it goes. Each case is a separate
``ngfpetsc run`` process with a time limit, so one hanging case cannot stop the study.
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from ngfpetsc.output import write_json_and_markdown

ROOT = Path(__file__).resolve().parents[2]
BASE = ROOT / "runs" / "paper" / "fig2_theta28.0.toml"

# (label, --set assignments)
CASES = [
    ("paper W19 28.0 deg", []),
    ("paper W19 26.1 deg", ["control.theta_deg=26.1"]),
    ("near onset W10 22.0 deg 1 d", ["geometry.W=10", "geometry.spacing=1.0",
                                     "control.theta_deg=22.0"]),
    ("near onset W19 21.5 deg 1 d", ["geometry.spacing=1.0", "control.theta_deg=21.5"]),
    ("steep W19 31 deg", ["geometry.spacing=0.25", "control.theta_deg=31.0"]),
    ("narrow W5", ["geometry.W=5", "geometry.spacing=0.25"]),
    ("wide W40 0.5 d", ["geometry.W=40", "geometry.spacing=0.5"]),
    ("mu_w = 0 (friction law)", ["effects.mu_w=0.0", "geometry.spacing=0.5",
                                 "control.theta_deg=24"]),
    ("mu_w = 1.0", ["effects.mu_w=1.0", "geometry.spacing=0.25"]),
    ("no-slip walls 0.25 d", ["effects.walls=no_slip", "effects.mu_w=", "geometry.spacing=0.25",
                              "control.theta_deg=26"]),
    ("A = 1e-3", ["material.A=0.001", "geometry.spacing=0.5"]),
    ("A = 2", ["material.A=2.0", "geometry.spacing=0.5"]),
    ("coarse 2 d", ["geometry.spacing=2.0", "geometry.W=20"]),
    ("anisotropic dx = 4 dz", ["geometry.spacing=[1.0, 0.25]"]),
    ("deep H60", ["geometry.H=60", "geometry.spacing=1.0"]),
    ("deep H80", ["geometry.H=80", "geometry.spacing=1.0"]),
    ("deep H140 W19 1 d", ["geometry.H=140", "geometry.spacing=1.0"]),
    ("deep H300 W19 1 d", ["geometry.H=300", "geometry.spacing=1.0"]),
    ("deep H140 W142 1 d 24 deg", ["geometry.W=142", "geometry.H=140", "geometry.spacing=1.0",
                                   "control.theta_deg=24"]),
    ("deep H140 W142 1 d 22 deg", ["geometry.W=142", "geometry.H=140", "geometry.spacing=1.0",
                                   "control.theta_deg=22"]),
    ("deep H300 W142 1 d 23.7 deg", ["geometry.W=142", "geometry.H=300", "geometry.spacing=1.0",
                                     "control.theta_deg=23.7"]),
    ("wide W500 H20 1 d", ["geometry.W=500", "geometry.spacing=1.0"]),
    ("local rheology A = 0, 0.5 d", ["effects.rheology=local", "material.A=",
                                     "geometry.spacing=0.5"]),
    ("deep H60 W19 24 deg 0.5 d", ["geometry.H=60", "geometry.spacing=0.5",
                                   "control.theta_deg=24"]),
    ("bad guess: uniform fields", ["solver.initial_guess=uniform"]),
    ("bad guess: zero velocity", ["solver.initial_guess=zero_velocity"]),
    ("paper W19 28.0 deg, 2 ranks", [], 2),
    ("paper W19 28.0 deg, 3 ranks", [], 3),
    ("W142 H140 1 d 24 deg, 2 ranks", ["geometry.W=142", "geometry.H=140", "geometry.spacing=1.0",
                                       "control.theta_deg=24"], 2),
    # rank counts beyond 2 (more ranks than cores: oversubscribed, for the answer, not the time)
    ("paper W19 28.0 deg, 4 ranks", [], 4),
    ("W30 H30 0.25 d 27.5 deg, 3 ranks", ["geometry.W=30", "geometry.H=30",
                                          "geometry.spacing=0.25", "control.theta_deg=27.5"], 3),
    ("W30 H30 0.25 d 26.5 deg full width lu, 3 ranks",
     ["geometry.W=30", "geometry.H=30", "geometry.spacing=0.25", "control.theta_deg=26.5",
      "geometry.symmetry=none", "solver.preset=lu"], 3),
    ("deep H80, 3 ranks", ["geometry.H=80", "geometry.spacing=1.0"], 3),
    ("mu_w = 1.0, 4 ranks", ["effects.mu_w=1.0", "geometry.spacing=0.25"], 4),
    ("W142 H140 1 d 24 deg, 4 ranks", ["geometry.W=142", "geometry.H=140", "geometry.spacing=1.0",
                                       "control.theta_deg=24"], 4),
]
QUICK = {"paper W19 28.0 deg", "near onset W10 22.0 deg 1 d", "narrow W5", "coarse 2 d",
         "deep H60", "deep H80"}


def run_case(label, sets, out_root: Path, timeout: float, ranks: int = 1,
             options: tuple = ()) -> dict:
    """One case in its own process; ``options``: PETSc options added to every case."""
    from ngfpetsc.studies import run_cli
    out = out_root / "cases" / label.replace(" ", "_").replace("=", "").replace(",", "")
    r = run_cli(["run", BASE, "--no-plot", "-ngf_quiet"] + [a for s in sets for a in ("--set", s)]
                + list(options), out, ranks=ranks, timeout=timeout)
    err = [f"timed out after {timeout:.0f} s"] if r.exit is None else r.stderr.strip().splitlines()
    row = {"case": label, "exit": r.exit, "time_s": round(r.seconds, 2),
           **({"options": list(options)} if options else {})}
    try:
        if r.summary is None:
            raise KeyError("no summary.json")
        s = r.summary
        sv = s["solver"]
        walls = s.get("walls") or {}
        comp = max((w["max_complementarity"] for w in walls.values()), default=None)
        bounds = s.get("bounds") or {}     # null for an unconverged solve
        row.update({"converged": sv["converged"], "reason": sv["reason"],
                    "newton": sv.get("snes_its_total"), "Q_star": s.get("Q_star"),
                    "min_g": bounds.get("min_g"), "max_mu_over_mu2": bounds.get("max_mu_over_mu2"),
                    "complementarity": comp})
    except KeyError:          # no summary.json, or an incomplete one
        row.update({"converged": False, "reason": err[-1] if err else "no summary"})
    return row


def markdown(rows) -> str:
    head = "| case | converged / reason | Newton | time s | Q* | min g | max mu/mu_2 | compl. |\n"
    head += "|---|---|---|---|---|---|---|---|\n"
    fmt = lambda x, f: "" if x is None else format(x, f)  # noqa: E731
    body = "".join(
        f"| {r['case']} | {'yes' if r.get('converged') else r.get('reason', '')} | "
        f"{fmt(r.get('newton'), 'd')} | {r['time_s']:.1f} | {fmt(r.get('Q_star'), '.5g')} | "
        f"{fmt(r.get('min_g'), '.2e')} | {fmt(r.get('max_mu_over_mu2'), '.3f')} | "
        f"{fmt(r.get('complementarity'), '.1e')} |\n" for r in rows)
    return head + body


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="only the fast subset")
    ap.add_argument("--out", default=str(ROOT / "runs" / "stress" / "results"))
    ap.add_argument("--timeout", type=float, default=600.0, help="seconds per case")
    ap.add_argument("--options", default="", help="PETSc options for every case, e.g. "
                    "'-ngf_ptc_power 3' (a solver variant measured against the default)")
    a = ap.parse_args()
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    cases = [c for c in CASES if not a.quick or c[0] in QUICK]
    rows, t0 = [], time.perf_counter()
    for k, (label, sets, *rest) in enumerate(cases):
        row = run_case(label, sets, out, a.timeout, ranks=rest[0] if rest else 1,
                       options=tuple(a.options.split()))
        rows.append(row)
        print(f"[{k + 1}/{len(cases)}] {label}: "
              f"{'converged' if row.get('converged') else row.get('reason')}"
              f" ({row['time_s']:.1f} s, {row.get('newton')} Newton)", flush=True)
        head = f"Every case with `{a.options}`.\n\n" if a.options else ""
        write_json_and_markdown(out, "matrix", rows, head + markdown(rows), indent=2)
    print(f"{len(rows)} cases in {time.perf_counter() - t0:.0f} s -> {out / 'matrix.md'}")


if __name__ == "__main__":
    main()
