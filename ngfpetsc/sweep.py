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
  naming it; a point that fails at solve time becomes a row with ``converged = false``;
* ``sweep.ranks_per_point = k`` spreads the points over groups of k ranks (:func:`run_sweep`),
  each point's row then lives in its directory (``points/<k>/row.json``) and rank 0 builds the
  table from those.
"""
from __future__ import annotations

import csv
import io
import json
import time
from pathlib import Path

from petsc4py import PETSc

from . import __version__, parallel, provenance
from .column import NoFlowError, require_steady_flow
from .output import atomic_path, clear_other_kind, write_results
from .scene import Scene, SceneError

COLUMNS = ["value", "converged", "theta_deg", "Q_star", "Q_star_error", "Q_prime", "v_max",
           "v_max_prime", "h_flow", "lambda", "snes_its", "wall_time_s", "reason"]


def point_scenes(scene: Scene) -> list[Scene]:
    """The scenes of every sweep point (raises SceneError naming the sweep key if one is bad)."""
    key, values = scene.data["sweep"]["key"], scene.data["sweep"]["values"]
    other = {"control.Q_star": "control.theta_deg", "control.theta_deg": "control.Q_star"}
    changes = {"sweep.key": None, "sweep.values": None, "sweep.ranks_per_point": None}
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


def _done_rows(out_dir: Path, key: str) -> dict:
    """The converged rows of an earlier run of this sweep: the points' own rows, and the
    table's (an older sweep wrote only the table)."""
    out = {}
    try:
        data = json.loads((out_dir / "sweep.json").read_text())
        if data.get("key") == key:
            out = {json.dumps(r["value"]): r for r in data.get("rows", []) if r.get("converged")}
    except (OSError, ValueError):
        pass
    points = out_dir / "points"
    if points.is_dir():
        for d in sorted(points.iterdir()):
            try:
                r = json.loads((d / ROW_FILE).read_text())
            except (OSError, ValueError):
                continue
            if r.get("converged") and (r.get("fingerprint") or {}).get("scene") is not None:
                out[json.dumps(r["value"])] = r
    return out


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


ROW_FILE = "row.json"
"""A point's table row, in its directory (written by the rank that solved it)."""


def _write_row(out_dir: Path, row: dict):
    point_dir = out_dir / "points" / f"{row['point']:03d}"
    point_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(point_dir / ROW_FILE) as tmp:
        tmp.write_text(json.dumps(row, indent=1) + "\n")


def _rows_on_disk(out_dir: Path, records: list[dict]) -> list[dict]:
    """The rows this sweep has finished, in point order: a point directory's row counts only
    when its record is the one this sweep's point would have (not an older sweep's)."""
    rows = []
    for k, record in enumerate(records):
        try:
            row = json.loads((out_dir / "points" / f"{k:03d}" / ROW_FILE).read_text())
        except (OSError, ValueError):
            continue
        if row.get("point") == k and row.get("fingerprint") == record:
            rows.append(row)
    return rows


def _write_table(out_dir: Path, key: str, records: list[dict]) -> list[dict]:
    """sweep.json and sweep.csv from the finished points' rows (``records``: the points'
    fingerprints); returns the rows."""
    rows = _rows_on_disk(out_dir, records)
    with atomic_path(out_dir / "sweep.json") as tmp:
        tmp.write_text(json.dumps({"key": key, "rows": rows}, indent=2) + "\n")
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, extrasaction="ignore")
    w.writeheader()
    for r in rows:
        w.writerow(r)
    with atomic_path(out_dir / "sweep.csv") as tmp:
        tmp.write_text(buf.getvalue())
    return rows


def run_sweep(scene: Scene, out_dir: Path, plot: bool = True) -> list[dict]:
    """Run every point of ``scene``'s sweep (collective over PETSc's world); returns the table
    rows (on every rank).

    With ``sweep.ranks_per_point = k`` (default: every rank) the world's N ranks form N / k
    groups, each on its own communicator; group g solves the g-th contiguous block of the
    points in order, each point warm-started from the one before it in the block (so the
    first point of every block starts cold). Each group's first rank writes its points'
    directories (``points/<k>/`` with ``row.json``, the point's table row); the world's rank 0
    writes the table from the rows on disk after each of its own points and at the end. The
    groups meet at the end also after Ctrl-C or an error in one of them: then every rank
    raises KeyboardInterrupt, or a RuntimeError naming the group and its error."""
    from mpi4py import MPI
    key = scene.data["sweep"]["key"]
    points = point_scenes(scene)
    world = PETSc.COMM_WORLD.tompi4py()
    out_dir = Path(out_dir)
    if world.Get_rank() == 0:
        out_dir.mkdir(parents=True, exist_ok=True)
        clear_other_kind(out_dir, sweep=True)
        _remove_points_beyond(out_dir / "points", len(points))
    done = world.bcast(_done_rows(out_dir, key) if world.Get_rank() == 0 else None, root=0)
    per_point = int(scene.data["sweep"].get("ranks_per_point") or world.Get_size())
    sub, color, groups = parallel.groups_of(world, per_point)
    comm = PETSc.Comm(sub) if sub is not None else PETSc.COMM_WORLD
    n = len(points)
    mine = parallel.blocks(n, groups)[color]
    records = [fingerprint(sc) for sc in points]
    t0 = time.perf_counter()
    interrupted, error, raised = False, None, None
    try:
        # (every group meets the others below, also after Ctrl-C or an error: a group that
        # finished its points waits there, and would wait for ever for one that skipped it)
        try:
            computed = _run_points(scene, points, records, mine, done, out_dir, plot, comm,
                                   label=f"[group {color + 1}/{groups}] " if groups > 1 else "")
        except KeyboardInterrupt:
            computed, interrupted = 0, True
        except Exception as exc:
            computed, raised = 0, exc
            error = f"group {color + 1}/{groups}: {type(exc).__name__}: {exc}"
        counts = world.allreduce(computed, op=MPI.SUM)
        stops = world.allgather((interrupted, error))
    finally:
        if world.Get_rank() == 0:      # also after Ctrl-C: every finished point is in the table
            rows = _write_table(out_dir, key, records)
        if sub is not None:
            sub.Free()
    if any(i or e for i, e in stops):
        if any(i for i, _ in stops):
            raise KeyboardInterrupt
        if raised is not None and world.Get_size() == 1:
            raise raised
        raise RuntimeError("sweep: " + "; ".join(e for _, e in stops if e))
    rows = world.bcast(rows if world.Get_rank() == 0 else None, root=0)
    failed = sum(1 for r in rows if not r.get("converged"))
    PETSc.Sys.Print(f"sweep: {n} points ({counts} computed, {failed} failed) in "
                    f"{time.perf_counter() - t0:.1f} s; table {out_dir / 'sweep.csv'}")
    return rows


def _run_points(scene: Scene, points: list, records: list, mine: list, done: dict,
                out_dir: Path, plot: bool, comm, label: str) -> int:
    """Solve the points ``mine`` (indices, in order) on ``comm``, each warm-started from the
    one before it; writes each point's directory and row. Returns the number computed."""
    key, values = scene.data["sweep"]["key"], scene.data["sweep"]["values"]
    rank = comm.getRank()
    world0 = PETSc.COMM_WORLD.getRank() == 0

    def say(msg):
        if rank == 0:
            print(label + msg, flush=True)

    warm_ok = not key.startswith("geometry.")
    prev, t0, computed, n = None, time.perf_counter(), 0, len(points)
    for j, k in enumerate(mine):
        value, sc, record = values[k], points[k], records[k]
        tag = json.dumps(value)
        if tag in done and done[tag].get("fingerprint") == record and done[tag].get("point") == k:
            say(f"sweep point {k + 1}/{n}: {key} = {value}: done before, skipped")
            if rank == 0:
                _write_row(out_dir, done[tag])
            prev = None
            continue
        elapsed = time.perf_counter() - t0
        left = "" if computed == 0 else \
            f", about {elapsed / computed * (len(mine) - j):.0f} s left"
        again = ""
        if tag in done:
            again = "; the earlier result is recomputed, its run differs: " + \
                "; ".join(changed_keys(done[tag].get("fingerprint"), record))
        say(f"sweep point {k + 1}/{n}: {key} = {value} ({elapsed:.0f} s elapsed{left}){again}")
        X0 = prev.start_state if (warm_ok and prev is not None and prev.converged
                                  and not prev.static) else None
        sol = _solve_point(sc, X0, comm, out_dir, value, f"{k + 1}/{n}", k, record, say)
        computed += 1
        if sol is not None:
            row = _point_row(sol, sc, out_dir / "points" / f"{k:03d}", plot, value, k, record)
            if rank == 0:
                _write_row(out_dir, row)
                say(f"sweep point {k + 1}/{n}: " + point_line(row))
        if world0:
            _write_table(out_dir, key, records)
        prev = sol
    return computed


def _solve_point(sc: Scene, X0, comm, out_dir: Path, value, which: str, k: int, record: dict,
                 say):
    """One point's solve (angle or flow-rate control, warm-started from ``X0``); None, with
    its row written, when the scene has no steady flow (a failed point is a row, not the end
    of the sweep)."""
    from .flow_control import solve_flow_rate
    from .solver import solve
    try:
        if sc.Q_star is not None:
            return solve_flow_rate(sc, verbose=False, comm=comm)
        return solve(sc, X0=X0, verbose=False, comm=comm, starts_others=True)
    except NoFlowError as exc:
        say(f"sweep point {which}: no steady flow: {exc}")
        if comm.getRank() == 0:
            _write_row(out_dir, {"value": value, "converged": False,
                                 "reason": f"no steady flow: {exc}", "point": k,
                                 "fingerprint": record})
        return None


def _point_row(sol, sc: Scene, point_dir: Path, plot: bool, value, k: int,
               record: dict) -> dict | None:
    """Write one solved point's directory (with its error estimate if the scene asks) and
    return its table row (on the group's first rank; None elsewhere)."""
    from .error_estimate import attach
    sol = attach(sol)
    summary = write_results(sol, point_dir, plot=plot, sweep_point=True)
    if summary is None:
        return None
    row = {c: summary.get(c) for c in COLUMNS if c in summary}
    q_err = ((sol.error_estimate or {}).get("Q_star") or {}).get("abs")
    if q_err is not None:
        row["Q_star_error"] = q_err
    search = sol.control or {}       # flow-rate control: the whole search's cost
    row.update({"value": value, "converged": bool(sol.converged), "reason": sol.reason,
                "snes_its": int(search.get("snes_its_total", sol.snes_its_total)),
                "wall_time_s": search.get("wall_time_s", sol.wall_time_s),
                "point": k, "fingerprint": record})
    return row
