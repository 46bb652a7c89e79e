"""What scripted studies share (the benchmarks and studies under ``runs/``, and yours): one run
of the command line in a directory of its own, read back through its ``summary.json``
(:func:`run_cli`), one solve in this process with the quantities the outputs report
(:func:`solve_and_collect`), a probe of how much of a second core the machine gives just
then (:func:`two_process_capacity`), for the timing studies' parallel runs, and PETSc's
``-log_view`` event tables read back (:func:`log_stages`).

>>> r = CliRun(exit=0, seconds=1.0, summary={"Q_star": 1.0}, stderr="", out=Path("o"))
>>> r.ok, r.last_error
(True, '')
>>> CliRun(exit=None, seconds=9.0, summary=None, stderr="", out=Path("o")).last_error
'timed out'
>>> log = ("--- Event Stage 0: Main Stage\\n"
...        "SNESSolve              2 1.0 1.3939e+00 1.0 5.79e+09 1.0 0.0e+00 0.0e+00 0.0e+00 83\\n"
...        "--- Event Stage 2: MG Apply\\n"
...        "MGSmooth Level 0     128 1.0 1.8530e-01 1.0 4.89e+09 1.0 0.0e+00 0.0e+00 0.0e+00 11\\n"
...        "--- Event Stage 0: Main Stage\\n"
...        "           Viewer     1              0            0     0.\\n")
>>> log_stages(log)
{'Main Stage': {'SNESSolve': (2, 1.3939)}, 'MG Apply': {'MGSmooth Level 0': (128, 0.1853)}}
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
"""The repository (or installation) root: the directory the command runs in."""


@dataclass(frozen=True)
class CliRun:
    """The result of :func:`run_cli`."""

    exit: int | None
    """The exit status; None when the run was stopped at its time limit."""
    seconds: float
    """Wall time of the whole process (start-up, solve and output)."""
    summary: dict | None
    """This run's ``summary.json``; None when it wrote none (a crash, a time-out, an input
    error). Never an earlier run's: the directory is emptied first."""
    stderr: str
    out: Path
    stdout: str = ""
    """Standard output: the Newton progress lines and monitors (empty after a time-out)."""

    @property
    def ok(self) -> bool:
        return self.exit == 0 and self.summary is not None

    @property
    def last_error(self) -> str:
        """The last line of standard error ('timed out' after a time-out), for a table cell."""
        if self.exit is None:
            return "timed out"
        lines = self.stderr.strip().splitlines()
        return lines[-1] if lines else ""


def run_cli(args: list, out: Path, ranks: int = 1, timeout: float | None = None,
            env: dict | None = None, tree: Path | None = None) -> CliRun:
    """``python -m ngfpetsc <args> --out <out>`` (under ``mpiexec -n ranks`` for ranks > 1,
    oversubscribed where ranks exceed the cores), in a fresh ``out``: the directory is removed
    before the run, so a run that writes nothing is never read as an older one's summary.
    ``tree``: another checkout's root whose package runs instead (an A/B comparison of two
    commits, ``runs/bench/repeat.py``); relative paths in ``args`` are then from that tree."""
    out = Path(out).resolve()          # the child runs elsewhere (ROOT or ``tree``)
    shutil.rmtree(out, ignore_errors=True)
    cmd = [sys.executable, "-m", "ngfpetsc", *map(str, args), "--out", str(out)]
    if ranks > 1:          # more ranks than cores: --oversubscribe (OpenMPI 4 and 5)
        cmd = [shutil.which("mpiexec") or "mpiexec", "-n", str(ranks), "--oversubscribe"] + cmd
    run_env = dict(os.environ)
    run_env.setdefault("OMPI_MCA_rmaps_base_oversubscribe", "1")
    run_env.update(env or {})
    if hasattr(os, "geteuid") and os.geteuid() == 0:      # OpenMPI refuses root otherwise
        run_env.setdefault("OMPI_ALLOW_RUN_AS_ROOT", "1")
        run_env.setdefault("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
    if tree is not None:
        run_env["PYTHONPATH"] = str(tree)
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, cwd=tree or ROOT, env=run_env, capture_output=True, text=True,
                           timeout=timeout)
        code, err, printed = p.returncode, p.stderr, p.stdout
    except subprocess.TimeoutExpired:
        code, err, printed = None, "", ""
    seconds = time.perf_counter() - t0
    try:
        summary = json.loads((out / "summary.json").read_text())
    except (OSError, ValueError):
        summary = None
    return CliRun(exit=code, seconds=seconds, summary=summary, stderr=err, out=out, stdout=printed)


def command_line(script, argv) -> str:
    """``python <script> <argv>`` as typed from the repository's root, quoted for a shell: the
    first line of a study's result file names the command that wrote it.

    >>> command_line(ROOT / "runs" / "bench" / "repeat.py", ["--repeats", "6", "--with", "-a 1"])
    "python runs/bench/repeat.py --repeats 6 --with '-a 1'"
    """
    import shlex
    return shlex.join(["python", str(Path(script).resolve().relative_to(ROOT)),
                       *map(str, argv)])


EVENT_LINE = re.compile(r"^(?P<name>[A-Za-z][\w ]*?)\s+(?P<calls>\d+)\s+[\d.]+\s+"
                        r"(?P<time>\d\.\d+e[+-]\d+)\s")
"""A row of ``-log_view``'s event table: the event's name (it may hold spaces, "MGSmooth
Level 0"), its calls, the max/min ratio, the slowest rank's time (s)."""


def log_stages(text: str) -> dict:
    """{log stage: {event: (calls, the slowest rank's time in s)}} from the event table of a
    ``-log_view`` text (the object-count table that follows it repeats the stage headings and
    is not read)."""
    stages, current = {}, None
    for line in text.splitlines():
        head = re.match(r"^--- Event Stage \d+: (.*)$", line)
        if head:
            if head.group(1) in stages:
                break
            current = stages.setdefault(head.group(1), {})
            continue
        m = EVENT_LINE.match(line)
        if current is not None and m and m.group("name") not in current:
            current[m.group("name")] = (int(m.group("calls")), float(m.group("time")))
    return stages


CAPACITY_PROBE = "s = 0\nfor i in range(3_000_000):\n    s += i * i\n"
"""The task :func:`two_process_capacity` times: about 0.4 s of pure Python (no memory
traffic, no threads)."""


def two_process_capacity(timeout: float = 60.0) -> float | None:
    """2 t_1 / t_2, with t_1 the wall time (s) of :data:`CAPACITY_PROBE` alone and t_2 that of
    two copies started together, until the later one ends: about 2 when the machine gives the
    second process a whole core, about 1 when the two share one. One probe is a sample of a
    fraction of a second, interpreter start-up included, on a machine whose state can change
    within seconds: an indicator of the spell a timing ran in, not a bound on its speed-up.
    None when a probe process fails or outlasts ``timeout``."""
    def timed(n: int) -> float | None:
        t = time.perf_counter()
        procs = [subprocess.Popen([sys.executable, "-c", CAPACITY_PROBE]) for _ in range(n)]
        try:
            codes = [proc.wait(timeout=timeout) for proc in procs]
        except subprocess.TimeoutExpired:
            for proc in procs:
                proc.kill()
            return None
        return time.perf_counter() - t if not any(codes) else None
    try:
        alone, both = timed(1), timed(2)
    except OSError:
        return None
    return None if alone is None or not both else round(2.0 * alone / both, 2)


@dataclass(frozen=True)
class Solved:
    """The result of :func:`solve_and_collect`."""

    solution: object
    """The ``ngfpetsc.solution.Solution`` (its state stays usable: a warm start's ``X0``)."""
    data: dict | None
    """``output.collect`` of it (the scalars of summary.json, profiles, fields, walls) on the
    first rank; None elsewhere and when the solve did not converge."""
    seconds: float
    """Wall time of the solve and the collection."""

    @property
    def scalars(self) -> dict:
        """summary.json's scalars (RuntimeError where there are none: a failed solve, or a
        rank other than the first)."""
        if self.data is None:
            raise RuntimeError("no outputs: the solve did not converge, or this is not the "
                               "first rank")
        return self.data["scalars"]


def solve_and_collect(scene, X0=None, comm=None, require: bool = True,
                      starts_others: bool = True) -> Solved:
    """``solver.solve(scene)`` (quiet), then ``output.collect``. ``require``: a solve that
    does not converge raises RuntimeError naming the scene and the reason; else it is
    returned with ``data`` None (a study that records failures). ``starts_others``
    (``solver.solve``): studies warm-start their chains of angles from these solutions
    (``Solution.start_state``), so by default the scene's grid keeps its nodal stage."""
    from .output import collect
    from .solver import solve
    t0 = time.perf_counter()
    sol = solve(scene, X0=X0, verbose=False, comm=comm, starts_others=starts_others)
    if not sol.converged:
        if require:
            g = scene.geometry
            raise RuntimeError(f"{scene.name} (W = {g.W:g}, H = {g.H:g}, spacing {g.dx:g} x "
                               f"{g.dz:g} d, theta = {scene.theta_deg:g} deg): {sol.reason}")
        return Solved(sol, None, time.perf_counter() - t0)
    data = collect(sol)
    return Solved(sol, data, time.perf_counter() - t0)
