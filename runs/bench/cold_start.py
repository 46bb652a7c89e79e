"""The cold start of the nonlinear solve: Newton iterations of the first grid level, per phase.

    python runs/bench/cold_start.py            # about 5 min, one job at a time
    python runs/bench/cold_start.py --quick    # the default configuration only
    python runs/bench/cold_start.py --options '-ngf_ptc_power 3 -ngf_ptc_max_growth 4
        -ngf_guess_floor 1e-24' --variants rule --name cold_start_ser3   # a rule measured
    python runs/bench/cold_start.py --variants late --name cold_start_late_parts
        # the deep-tail rule's late parts (LATE_RULE as --options unless given)

Every case is the cold 1 d level of a wide channel, solved alone (``geometry.spacing = 1``, so
the level is the whole nodal solve; its cell-mean stage that follows is not counted) in a
separate process, on 1, 2 and 3 ranks and from a start perturbed at the level of roundoff
(``-ngf_start_perturbation 1e-10``, and -1e-10: two different perturbations). The question is
how many Newton steps the start costs and whether that number depends on roundoff (issue: at
most 20 steps, counts within 3 of each other). The variants section measures the column
guess's wall drag (``-ngf_guess_drag``; the default is the centre-drag share of
``column.centre_drag_factor``), its tail floor (``-ngf_guess_floor``) and PTC from the first
step (``--variants start``, the default), or the parts of a pseudo-time step rule given with
``--options`` (``--variants rule``), or the late parts of the deep-tail rule (``--variants
late``, with the rule itself as the default ``--options``: then on every case, also those whose
guess does not reach the floor), on the same cases, one rank. ``--options`` go to every run
(a variant's own options after them: the later one wins). Writes
``runs/bench/results/<name>.{json,md}`` (``--name``, default ``cold_start``).
"""
from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from ngfpetsc.pseudo_transient import DEEP_TAIL_RULE

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs" / "bench" / "results"
SCENE = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"

CASES = [   # (label, W, H, theta_deg)
    ("W142 H140 21.7", 142.0, 140.0, 21.7),
    ("W142 H140 23.7", 142.0, 140.0, 23.7),
    ("W142 H140 24.0", 142.0, 140.0, 24.0),
    ("W200 H60 23.7", 200.0, 60.0, 23.7),
    ("W71 H71 23.7", 71.0, 71.0, 23.7),
    ("W19 H80 28.0", 19.0, 80.0, 28.0),
]
RUNS = [    # (label, ranks, extra options)
    ("1 rank", 1, []),
    ("2 ranks", 2, []),
    ("3 ranks", 3, []),
    ("1 rank, +1e-10", 1, ["-ngf_start_perturbation", "1e-10"]),
    ("1 rank, -1e-10", 1, ["-ngf_start_perturbation", "-1e-10"]),
    ("2 ranks, +1e-10", 2, ["-ngf_start_perturbation", "1e-10"]),
]
VARIANTS = {  # (label, options), one rank
    "start": [
        ("drag 1 (full, the guess before)", ["-ngf_guess_drag", "1"]),
        ("drag 0.5", ["-ngf_guess_drag", "0.5"]),
        ("floor 1e-16", ["-ngf_guess_floor", "1e-16"]),
        ("ptc first", ["-ngf_globalization", "ptc"]),
    ],
    # with --options '-ngf_ptc_power 3 -ngf_ptc_max_growth 4 -ngf_guess_floor 1e-24': each part
    # of that rule taken back (a later option wins)
    "rule": [
        ("SER before: power 2, uncapped, floor 1e-12",
         ["-ngf_ptc_power", "2", "-ngf_ptc_max_growth", "1e300", "-ngf_guess_floor", "1e-12"]),
        ("power 3 uncapped", ["-ngf_ptc_max_growth", "1e300"]),
        ("power 2 (capped at 4)", ["-ngf_ptc_power", "2"]),
        ("floor 1e-12", ["-ngf_guess_floor", "1e-12"]),
    ],
    # with --options "$LATE_RULE" (the deep-tail rule of pseudo_transient.DEEP_TAIL_RULE as
    # options, so on every case): each late part taken back or moved, and the Krylov check
    "late": [
        ("cap 4 throughout", ["-ngf_ptc_late_dtau", "1e300"]),
        ("cap 16 from the first step", ["-ngf_ptc_max_growth", "16"]),
        ("no linear step", ["-ngf_ptc_linear_step_dtau", "1e300"]),
        ("linear step from dtau 300", ["-ngf_ptc_linear_step_dtau", "300"]),
        ("linear step from dtau 1e4", ["-ngf_ptc_linear_step_dtau", "1e4"]),
        ("Krylov residual check 0.5", ["-pc_gmg_residual_check", "0.5"]),
        ("late floor 2", ["-ngf_ptc_late_min_growth", "2"]),
        ("late floor 3", ["-ngf_ptc_late_min_growth", "3"]),
        ("late floor 4", ["-ngf_ptc_late_min_growth", "4"]),
    ],
}
LATE_RULE = " ".join(f"-ngf_{name} {value:g}" for name, value in DEEP_TAIL_RULE.items())
"""pseudo_transient.DEEP_TAIL_RULE as options (for ``--variants late``)."""
TIMEOUT = 300.0
PHASE_KEYS = ("phase", "its", "converged", "wall_time_s", "walls", "ptc_rule",
              "linear_step_from", "residual_check")
"""The keys of a phase record (``newton._phase_record``) kept in cold_start.json."""


def solve_first_level(W: float, H: float, theta: float, ranks: int, extra: list) -> dict:
    """One cold 1 d solve in a fresh directory; the first stage's record from summary.json."""
    from ngfpetsc.studies import run_cli
    out = Path(tempfile.mkdtemp(prefix="cold_start_"))
    r = run_cli(["run", SCENE, "--no-plot", "-ngf_quiet", "-options_left", "0",
                 "--set", f"geometry.W={W}", "--set", f"geometry.H={H}",
                 "--set", f"control.theta_deg={theta}", "--set", "geometry.spacing=1"] + extra,
                out / "o", ranks=ranks, timeout=TIMEOUT)
    code, err = r.exit, (f"timed out after {TIMEOUT:.0f} s" if r.exit is None else r.stderr)
    row = {"exit": code, "process_s": round(r.seconds, 2)}
    try:
        if r.summary is None:
            raise KeyError("no summary.json")
        sv = r.summary["solver"]
        first = sv["levels"][0]
        row.update(converged=first["converged"], newton=first["snes_its"],
                   seconds=round(first["wall_time_s"], 2),
                   phases=[{k: p[k] for k in PHASE_KEYS if k in p}
                           for p in first.get("phases", [])])
    except (KeyError, IndexError):      # no summary.json, an incomplete one, no level
        row.update(converged=False, reason=(err or "?").strip().splitlines()[-1:])
    shutil.rmtree(out, ignore_errors=True)
    return row


def phases_text(row: dict) -> str:
    if not row.get("phases"):
        return str(row.get("reason", "failed"))
    return ", ".join(f"{p['phase']}{' vi' if p.get('walls') else ''} {p['its']}"
                     f"{'' if p['converged'] else '!'}" for p in row["phases"])


def table(rows: list, columns: list) -> list[str]:
    md = ["| case | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for label, *_ in CASES:
        cells = []
        for c in columns:
            r = next((r for r in rows if r["case"] == label and r["run"] == c), None)
            cells.append("" if r is None else
                         (f"{r['newton']} ({phases_text(r)}), {r['seconds']:.2f} s"
                          if r.get("converged") else f"failed ({phases_text(r)})"))
        md.append(f"| {label} | " + " | ".join(cells) + " |")
    return md


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the default configuration only")
    ap.add_argument("--options", default="", help="PETSc options for every run")
    ap.add_argument("--variants", choices=sorted(VARIANTS), default="start")
    ap.add_argument("--name", default="cold_start", help="stem of the result files")
    args = ap.parse_args()
    from ngfpetsc.studies import command_line
    command = command_line(__file__, sys.argv[1:])
    if args.variants == "rule" and not args.options:
        ap.error("--variants rule takes a rule back part by part: give the rule with --options")
    if args.variants == "late" and not args.options:
        args.options = LATE_RULE
    base = args.options.split()
    variants = VARIANTS[args.variants]
    rows = []
    plan = [(c, r) for c in CASES for r in RUNS]
    if not args.quick:
        plan += [(c, (label, 1, opts)) for c in CASES for label, opts in variants]
    for k, ((case, W, H, theta), (run, ranks, extra)) in enumerate(plan):
        row = {"case": case, "run": run, "W": W, "H": H, "theta_deg": theta, "ranks": ranks,
               "options": base + extra, **solve_first_level(W, H, theta, ranks, base + extra)}
        rows.append(row)
        print(f"[{k + 1}/{len(plan)}] {case}, {run}: "
              f"{row.get('newton', '-')} Newton ({phases_text(row)}), "
              f"{row.get('seconds', float('nan')):.2f} s", flush=True)
    md = ["# Cold start: the 1 d level of wide channels", "",
          f"`{command}`: each cell is the Newton iterations of the cold "
          "1 d level (phases: newton, ptc, `vi` = SNESVI fallback, `!` = the phase stopped "
          "without converging), and its time. One job at a time on this machine."
          + (f" Every run with `{args.options}`." if base else ""), "",
          "## Default configuration: ranks and roundoff", ""]
    md += table(rows, [r[0] for r in RUNS])
    if not args.quick:
        md += ["", "## Variants of the start (1 rank)" if args.variants == "start" else
               "## The rule taken back part by part (1 rank)" if args.variants == "rule" else
               "## The deep-tail rule's late parts taken back or moved (1 rank)", ""]
        md += table(rows, [v[0] for v in variants])
    from ngfpetsc.output import write_json_and_markdown
    write_json_and_markdown(RESULTS, args.name, rows, "\n".join(md) + "\n")
    print("\n".join(md))


if __name__ == "__main__":
    main()
