"""Sweeps: one scene, one key, a list of values, one table row per value.

A scene with a ``[sweep]`` table (``key = "control.theta_deg"``, ``values = [24, 25, 26]``) runs
every value in turn:

* each point is the scene with that key set (validated up front, before any solve);
* each point starts from the previous point's solution when the grid is the same (every key
  outside ``geometry``); a geometry sweep starts each point afresh;
* progress is printed as ``point k/n``, with the elapsed time and an estimate of the time left;
* after every point ``sweep.json`` and ``sweep.csv`` are rewritten atomically, and the point's
  own outputs go to ``points/<k>/``;
* a restarted sweep reads ``sweep.json`` and skips a point already done only when it converged
  and its record (:func:`fingerprint`: the point's whole scene, the ngfpetsc version and the
  PETSc options that can change the answer) is the one this run would produce; any other
  point is recomputed, and the message names what changed. An interrupted sweep loses at
  most the point it was on;
* a point whose angle admits no steady flow (tan theta >= mu_2) is refused before any solve,
  naming it; a point that fails at solve time becomes a row with ``converged = false``.
"""
from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path

from petsc4py import PETSc

from . import __version__, provenance
from .column import NoFlowError, require_steady_flow
from .output import atomic_path, clear_other_kind, write_results
from .scene import Scene, SceneError

COLUMNS = ["value", "converged", "theta_deg", "Q_star", "Q_star_error", "Q_prime", "v_max",
           "v_max_prime", "h_flow", "lambda", "snes_its", "wall_time_s", "reason"]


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
            sc = scene.replace(**changes, **{key: value})
        except SceneError as exc:
            raise SceneError(f"sweep.values[{k}] = {value!r}: {exc}") from None
        if sc.theta_deg is not None:
            try:
                require_steady_flow(sc.theta, sc.material)
            except NoFlowError as exc:
                raise SceneError(f"sweep.values[{k}] = {value!r}: {exc}") from None
        out.append(sc)
    return out


DIAGNOSTIC_OPTIONS = ("monitor", "view", "log", "help", "options_left", "ngf_quiet", "info",
                      "malloc", "draw", "converged_reason", "test_jacobian")
"""PETSc options containing one of these only report; every other option given to the run
counts as one that can change the answer (the conservative side)."""


def fingerprint(sc: Scene) -> dict:
    """What produced a point's result: its scene (every key but ``output.dir``), the ngfpetsc
    version and the hash of its sources (``provenance.source_hash``: a code change recomputes
    the point), and the PETSc options in the database that can change the answer."""
    data = json.loads(json.dumps(sc.data))
    data.get("output", {}).pop("dir", None)
    opts = {k: v for k, v in PETSc.Options().getAll().items()
            if not any(word in k for word in DIAGNOSTIC_OPTIONS)}
    return {"scene": data, "ngfpetsc": __version__, "source_sha256": provenance.source_hash(),
            "petsc_options": dict(sorted(opts.items()))}


def _flat(d, prefix=""):
    out = {}
    for k, v in (d or {}).items():
        if isinstance(v, dict) and k != "options":
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def changed_keys(old: dict | None, new: dict) -> list[str]:
    """Readable differences between two fingerprints ('a.b: 1 -> 2')."""
    if not old:
        return ["no record of what produced it"]
    a, b = _flat(old.get("scene")), _flat(new["scene"])
    out = [f"{k}: {a.get(k)!r} -> {b.get(k)!r}" for k in sorted(set(a) | set(b))
           if a.get(k) != b.get(k)]
    if old.get("ngfpetsc") != new["ngfpetsc"]:
        out.append(f"ngfpetsc {old.get('ngfpetsc')} -> {new['ngfpetsc']}")
    if old.get("source_sha256") != new["source_sha256"]:
        out.append(f"the code (source_sha256 {str(old.get('source_sha256'))[:12]} -> "
                   f"{new['source_sha256'][:12]})")
    if old.get("petsc_options") != new["petsc_options"]:
        out.append(f"PETSc options {old.get('petsc_options')} -> {new['petsc_options']}")
    return out


def _done_rows(path: Path, key: str) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    if data.get("key") != key:
        return {}
    return {json.dumps(r["value"]): r for r in data.get("rows", []) if r.get("converged")}


def _remove_points_beyond(points_dir: Path, n: int):
    """An earlier, longer sweep's point directories k >= n are not part of this sweep."""
    import shutil
    if points_dir.is_dir():
        for d in points_dir.iterdir():
            if d.is_dir() and d.name.isdigit() and int(d.name) >= n:
                shutil.rmtree(d)


def point_line(row: dict) -> str:
    """A finished point's result in one line: Q*, v_max, Newton steps and time, or why it
    failed."""
    if not row.get("converged"):
        return f"did not converge ({row.get('reason')})"
    q, vm = row.get("Q_star"), row.get("v_max")
    words = [f"Q* = {q:.6g}" if q is not None else "Q* = n/a",
             f"v_max = {vm:.6g}" if vm is not None else "v_max = n/a"]
    if row.get("theta_deg") is not None:
        words.insert(0, f"theta = {row['theta_deg']:.6g} deg")
    return ", ".join(words) + f" ({row['snes_its']} Newton, {row['wall_time_s']:.2f} s)"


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
        clear_other_kind(out_dir, sweep=True)
        _remove_points_beyond(out_dir / "points", len(points))
    done = PETSc.COMM_WORLD.tompi4py().bcast(
        _done_rows(out_dir / "sweep.json", key) if rank == 0 else None, root=0)
    warm_ok = not key.startswith("geometry.")
    rows, prev, t0, computed = [], None, time.perf_counter(), 0
    n = len(points)
    for k, (value, sc) in enumerate(zip(scene.data["sweep"]["values"], points)):
        tag = json.dumps(value)
        record = fingerprint(sc)
        if tag in done and done[tag].get("fingerprint") == record and done[tag].get("point") == k:
            PETSc.Sys.Print(f"sweep point {k + 1}/{n}: {key} = {value}: done before, skipped")
            rows.append(done[tag])
            prev = None
            continue
        elapsed = time.perf_counter() - t0
        left = "" if computed == 0 else \
            f", about {elapsed / computed * (n - k):.0f} s left"
        again = ""
        if tag in done:
            again = "; the earlier result is recomputed, its run differs: " + \
                "; ".join(changed_keys(done[tag].get("fingerprint"), record))
        PETSc.Sys.Print(f"sweep point {k + 1}/{n}: {key} = {value} "
                        f"({elapsed:.0f} s elapsed{left}){again}")
        X0 = prev.X if (warm_ok and prev is not None and prev.converged and not prev.static) else None
        try:
            if sc.Q_star is not None:
                sol = solve_flow_rate(sc, verbose=False)
            else:
                sol = solve(sc, X0=X0, verbose=False)
        except NoFlowError as exc:      # a failed point is a row, not the end of the sweep
            PETSc.Sys.Print(f"sweep point {k + 1}/{n}: no steady flow: {exc}")
            rows.append({"value": value, "converged": False, "reason": f"no steady flow: {exc}",
                         "point": k, "fingerprint": record})
            if rank == 0:
                _write_table(out_dir, key, rows)
            computed += 1
            prev = None
            continue
        computed += 1
        if sol.converged and not sol.static and sc.solver.get("error_estimate"):
            from .error_estimate import for_solution
            sol.error_estimate = for_solution(sol)
        summary = write_results(sol, out_dir / "points" / f"{k:03d}", plot=plot,
                                sweep_point=True)
        row = None
        if rank == 0:
            row = {c: summary.get(c) for c in COLUMNS if c in summary}
            q_err = ((sol.error_estimate or {}).get("Q_star") or {}).get("abs")
            if q_err is not None:
                row["Q_star_error"] = q_err
            search = sol.control or {}       # flow-rate control: the whole search's cost
            row.update({"value": value, "converged": bool(sol.converged), "reason": sol.reason,
                        "snes_its": int(search.get("snes_its_total", sol.snes_its_total)),
                        "wall_time_s": search.get("wall_time_s", sol.wall_time_s),
                        "point": k, "fingerprint": record})
        rows.append(PETSc.COMM_WORLD.tompi4py().bcast(row, root=0))
        if rank == 0:
            _write_table(out_dir, key, rows)
        PETSc.Sys.Print(f"sweep point {k + 1}/{n}: " + point_line(rows[-1]))
        prev = sol
    if rank == 0:          # also when every point was skipped: the table is this sweep's
        _write_table(out_dir, key, rows)
    failed = sum(1 for r in rows if not r.get("converged"))
    PETSc.Sys.Print(f"sweep: {n} points ({computed} computed, {failed} failed) in "
                    f"{time.perf_counter() - t0:.1f} s; table {out_dir / 'sweep.csv'}")
    return rows
