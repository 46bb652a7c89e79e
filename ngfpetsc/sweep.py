"""Sweeps: one scene, one key, a list of values, one table row per value.

A scene with a ``[sweep]`` table (``key = "control.theta_deg"``, ``values = [24, 25, 26]``) runs
every value in turn:

* each point is the scene with that key set (validated up front, before any solve);
* each point starts from the previous point's solution when the grid is the same (every key
  outside ``geometry``); a geometry sweep starts each point afresh;
* progress is printed as ``point k/n``, with the elapsed time and an estimate of the time left;
* after every point ``sweep.json`` and ``sweep.csv`` are rewritten atomically, and the point's
  own outputs go to ``points/<k>/``;
* a restarted sweep reads ``sweep.json`` and skips the values already done (same key, same value,
  converged), so an interrupted sweep loses at most the point it was on.
"""
from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path

from petsc4py import PETSc

from .output import atomic_path, write_results
from .scene import Scene, SceneError

COLUMNS = ["value", "converged", "theta_deg", "Q_star", "Q_prime", "v_max", "v_max_prime",
           "h_flow", "lambda", "snes_its", "wall_time_s", "reason"]


def point_scenes(scene: Scene) -> list[Scene]:
    """The scenes of every sweep point (raises SceneError naming the sweep key if one is bad)."""
    key, values = scene.data["sweep"]["key"], scene.data["sweep"]["values"]
    other = {"control.Q_star": "control.theta_deg", "control.theta_deg": "control.Q_star"}
    changes = {"sweep.key": None, "sweep.values": None}
    if key in other:                     # sweeping one control replaces the other
        changes[other[key]] = None
    out = []
    for k, value in enumerate(values):
        try:
            out.append(scene.replace(**changes, **{key: value}))
        except SceneError as exc:
            raise SceneError(f"sweep.values[{k}] = {value!r}: {exc}") from None
    return out


def _done_rows(path: Path, key: str) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    if data.get("key") != key:
        return {}
    return {json.dumps(r["value"]): r for r in data.get("rows", []) if r.get("converged")}


def _write_table(out_dir: Path, key: str, rows: list[dict]):
    with atomic_path(out_dir / "sweep.json") as tmp:
        tmp.write_text(json.dumps({"key": key, "rows": rows}, indent=2) + "\n")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    with atomic_path(out_dir / "sweep.csv") as tmp:
        tmp.write_text(buf.getvalue())


def run_sweep(scene: Scene, out_dir: Path, plot: bool = True) -> list[dict]:
    """Run every point of ``scene``'s sweep (collective); returns the table rows."""
    from .flow_control import solve_flow_rate
    from .solver import solve
    key = scene.data["sweep"]["key"]
    points = point_scenes(scene)
    rank = PETSc.COMM_WORLD.getRank()
    out_dir = Path(out_dir)
    if rank == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
    done = PETSc.COMM_WORLD.tompi4py().bcast(
        _done_rows(out_dir / "sweep.json", key) if rank == 0 else None, root=0)
    warm_ok = not key.startswith("geometry.")
    rows, prev, t0, computed = [], None, time.perf_counter(), 0
    n = len(points)
    for k, (value, sc) in enumerate(zip(scene.data["sweep"]["values"], points)):
        tag = json.dumps(value)
        if tag in done:
            PETSc.Sys.Print(f"sweep point {k + 1}/{n}: {key} = {value}: done before, skipped")
            rows.append(done[tag])
            prev = None
            continue
        elapsed = time.perf_counter() - t0
        left = "" if computed == 0 else \
            f", about {elapsed / computed * (n - k):.0f} s left"
        PETSc.Sys.Print(f"sweep point {k + 1}/{n}: {key} = {value} "
                        f"({elapsed:.0f} s elapsed{left})")
        X0 = prev.X if (warm_ok and prev is not None and prev.converged and not prev.static) else None
        if sc.Q_star is not None:
            sol = solve_flow_rate(sc, verbose=False)
        else:
            sol = solve(sc, X0=X0, verbose=False)
        computed += 1
        summary = write_results(sol, out_dir / "points" / f"{k:03d}", plot=plot)
        row = None
        if rank == 0:
            row = {c: summary.get(c) for c in COLUMNS if c in summary}
            row.update({"value": value, "converged": bool(sol.converged), "reason": sol.reason,
                        "snes_its": int(sol.snes_its_total), "wall_time_s": sol.wall_time_s})
        rows.append(PETSc.COMM_WORLD.tompi4py().bcast(row, root=0))
        if rank == 0:
            _write_table(out_dir, key, rows)
        prev = sol
    PETSc.Sys.Print(f"sweep: {n} points ({computed} computed) in "
                    f"{time.perf_counter() - t0:.1f} s; table {out_dir / 'sweep.csv'}")
    return rows
