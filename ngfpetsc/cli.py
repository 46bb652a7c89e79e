"""Command line: ``ngfpetsc run SCENE.toml [--out DIR] [--set key.path=value ...] [PETSc options]``.

Identical under ``mpiexec -n N``. Every argument that is not one of ngfpetsc's goes to PETSc,
so ``-snes_monitor``, ``-ksp_monitor``, ``-log_view``, ``-snes_test_jacobian`` and ``-help`` work;
``-help`` also lists ngfpetsc's own ``-ngf_*`` options. A PETSc option that nothing read by the
end of the run (a misspelt ``-snes_monitr``) is named in one line.

Exit status: 0 solved; 2 bad input (one line naming the key); 3 the solve did not converge;
4 the scene admits no steady flow; 5 solved, but a PETSc option given was never read.
"""
from __future__ import annotations

import sys
from pathlib import Path

USAGE = """usage: ngfpetsc run SCENE.toml [--out DIR] [--set section.key=value ...] [PETSc options]
       ngfpetsc fit SCENE.toml [--out DIR] [--set section.key=value ...] [PETSc options]
       ngfpetsc --version

  run               solve the scene (or its [sweep]) and write the fields and summary.json
  fit               fit the parameters of the scene's [fit] table to its data with TAO and
                    write fit.json and fit.png (docs/calibration.md; -tao_* options reach TAO)

  SCENE.toml        scene file (docs/usage.md lists every key)
  --out DIR         output directory (default: output.dir of the scene, else results/<scene>)
  --set K=V         override a scene key, e.g. --set control.theta_deg=26.1 (repeatable)
  --initial DIR     start from an earlier run's results in DIR (same W and H; see
                    solver.initial in docs/usage.md)
  --no-plot         skip flow.png
  --error-estimate  also solve the grids 2h and 4h: a grid-error estimate of every quantity
  PETSc options     anything else, e.g. -snes_monitor -log_view -help
                    (-ngf_* options are ngfpetsc's own: an unknown one is refused)
"""


class UsageError(Exception):
    pass


class VersionRequest(Exception):
    pass


def _scene_argument(rest: list[str]) -> tuple[str | None, list[str]]:
    """(the scene file, the other arguments): right after the command, or anywhere if it is
    named *.toml."""
    if rest and not rest[0].startswith("-"):
        return rest[0], rest[1:]
    named = [a for a in rest if a.endswith(".toml") and not a.startswith("-")]
    if not named:
        return None, rest
    return named[0], [a for a in rest if a is not named[0]]


def _known_ngf_option(a: str) -> str:
    """``a`` if it names an entry of ``config.OPTIONS``; else a UsageError with the nearest."""
    from .config import BY_NAME
    if a[len("-ngf_"):] not in BY_NAME:
        raise UsageError(f"unknown option {a!r}" + _did_you_mean(
            a, ["-ngf_" + n for n in BY_NAME]) + " (-help lists them)")
    return a


def split_args(argv: list[str]):
    """Split argv into (command, scene, out, sets, no_plot, petsc_args)."""
    if not argv or argv[0] in ("-h", "--help"):
        raise UsageError("")
    if argv[0] == "--version":
        raise VersionRequest()
    cmd, rest = argv[0], argv[1:]
    if cmd not in COMMANDS:
        raise UsageError(f"unknown command {cmd!r}" + _did_you_mean(cmd, COMMANDS))
    scene, rest = _scene_argument(rest)
    out = None
    sets: list[str] = []
    petsc: list[str] = []
    no_plot = False
    k = 0
    while k < len(rest):
        a = rest[k]
        if a in ("--out", "--set", "--initial"):
            if k + 1 >= len(rest):
                raise UsageError(f"{a} needs a value")
            if a == "--set":
                sets.append(rest[k + 1])
            elif a == "--initial":
                sets.append(_initial_key(rest[k + 1]))
            else:
                out = rest[k + 1]
            k += 2
            continue
        if a.startswith("--out="):
            out = a.split("=", 1)[1]
        elif a.startswith("--set="):
            sets.append(a.split("=", 1)[1])
        elif a.startswith("--initial="):
            sets.append(_initial_key(a.split("=", 1)[1]))
        elif a == "--no-plot":
            no_plot = True
        elif a == "--error-estimate":
            sets.append("solver.error_estimate=true")
        elif a == "--help":
            raise UsageError("")
        elif a.startswith("--"):
            raise UsageError(f"unknown flag {a.split('=', 1)[0]!r}"
                             + _did_you_mean(a.split("=", 1)[0], FLAGS))
        elif a.startswith("-ngf_"):
            petsc.append(_known_ngf_option(a))
        elif a.endswith(".toml") and scene is not None and not _petsc_value(petsc):
            raise UsageError(f"a second scene file {a!r}: one run takes one scene "
                             f"({scene!r}); a study over values is a [sweep] table")
        else:
            petsc.append(a)
        k += 1
    if scene is None and "-help" not in petsc:
        raise UsageError("missing SCENE.toml")
    return cmd, scene, out, sets, no_plot, petsc


FLAGS = ("--out", "--set", "--initial", "--no-plot", "--error-estimate", "--help",
         "--version")
COMMANDS = ("run", "fit")
FIT_REFUSES = ("solver.initial", "solver.error_estimate")
"""Keys (and so flags) of a single run that a fit does not take: its solves start from each
other, and the misfit is the grid's own."""


def _initial_key(directory: str) -> str:
    """``--initial DIR`` as the scene key it sets (the directory made absolute)."""
    return f"solver.initial={Path(directory).resolve()}"
UNKNOWN_TYPE = 86
"""PETSC_ERR_ARG_UNKNOWN_TYPE: a ``-*_type`` option names a type PETSc does not have."""


def _petsc_value(petsc: list[str]) -> bool:
    """Whether the next argument is the value of the PETSc option just before it."""
    return bool(petsc) and petsc[-1].startswith("-") and not petsc[-1].startswith("--")


def _did_you_mean(word: str, choices) -> str:
    import difflib
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""


def versions() -> str:
    """``ngfpetsc --version``: this package (and its git commit), PETSc, petsc4py, mpi4py, numpy."""
    import mpi4py
    import numpy
    import petsc4py
    petsc4py.init([])
    from petsc4py import PETSc

    from . import provenance
    code = provenance.code()
    commit = f", commit {code['commit'][:12]}{' (modified)' if code.get('dirty') else ''}" \
        if "commit" in code else ""
    petsc = ".".join(str(v) for v in PETSc.Sys.getVersion())
    return (f"ngfpetsc {code['ngfpetsc_version']}{commit}, sources {code['source_sha256'][:12]}\n"
            f"PETSc {petsc}, petsc4py {petsc4py.__version__}, mpi4py {mpi4py.__version__}, "
            f"numpy {numpy.__version__}")


def fail(code: int, msg: str) -> int:
    """Say ``msg`` as an error (on rank 0) and return the exit status ``code``."""
    from mpi4py import MPI
    if MPI.COMM_WORLD.Get_rank() == 0:
        print(f"ngfpetsc: error: {msg}", file=sys.stderr)
    return code


def _checked_scene(cmd: str, scene_path, sets: list[str]):
    """(scene, None), or (None, why) when the scene file, a ``--set`` or the command refuses
    it (a [fit] table for ``run``, none for ``fit``, keys a fit does not take)."""
    from .scene import SceneError, load_scene
    try:
        scene = load_scene(scene_path, sets)
    except SceneError as exc:
        return None, str(exc)
    if cmd == "run" and scene.data.get("fit"):
        return None, (f"{scene_path}: has a [fit] table: calibrate with `ngfpetsc fit "
                      f"{scene_path}` (or leave [fit] out to solve it)")
    if cmd == "fit":
        if not scene.data.get("fit"):
            return None, f"fit: {scene_path} has no [fit] table (docs/calibration.md)"
        for key in FIT_REFUSES:
            section, name = key.split(".")
            if scene.data[section].get(name):
                return None, (f"{key}: not for a fit (its solves start from each other; the "
                              "misfit is on the scene's own grid)")
    return scene, None


def _warn(scene, out_dir: Path, fixed_dir_overwritten: bool) -> None:
    """What a run is warned of before it starts: a fixed output.dir that --set makes it
    overwrite, and the caveat of the scene's wall kind (``wall_laws.WallKind.caveat``)."""
    from .wall_laws import kind_of
    if fixed_dir_overwritten:
        print(f"ngfpetsc: warning: --set changed the scene, but its output.dir is fixed: "
              f"{out_dir} is overwritten with this run (give --out DIR to keep both)",
              file=sys.stderr)
    caveat = kind_of(scene.effects.walls).caveat
    if caveat:
        print(f"ngfpetsc: warning: {caveat}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    try:
        cmd, scene_path, out, sets, no_plot, petsc_args = split_args(argv)
    except VersionRequest:
        print(versions())
        return 0
    except UsageError as exc:
        if str(exc):
            print(f"ngfpetsc: error: {exc}", file=sys.stderr)
        print(USAGE, file=sys.stderr if str(exc) else sys.stdout, end="")
        return 2 if str(exc) else 0

    scene = None
    if scene_path is not None:      # validate before PETSc starts: bad input fails fast
        scene, refused = _checked_scene(cmd, scene_path, sets)
        if refused:
            return fail(2, refused)

    import petsc4py
    # With PETSc options on the command line, PETSc lists at exit those no solve read
    petsc4py.init([sys.argv[0]] + petsc_args)
    from petsc4py import PETSc

    from . import config, interrupt

    rank = PETSc.COMM_WORLD.getRank()
    interrupt.install(announce=rank == 0)
    config.mark_used()
    if PETSc.Options().hasName("-help"):
        PETSc.Sys.Print(USAGE + "\n" + config.help_text() + "\n")
        if scene is None:
            return 0
    out_dir = Path(out or scene.output.get("dir") or Path("results") / scene.name).resolve()
    if rank == 0:
        _warn(scene, out_dir, fixed_dir_overwritten=bool(sets) and out is None
              and bool(scene.output.get("dir")))

    from .sizing import too_big
    refusal = too_big(scene, PETSc.COMM_WORLD.getSize())
    try:
        cfg = config.read(scene.solver)
    except config.OptionError as exc:
        return fail(2, str(exc))
    if refusal and not cfg.skip_size_check:
        return fail(2, refusal)
    try:
        if cmd == "fit":
            from .fit_cli import run_fit_command
            status = run_fit_command(scene, scene_path, out_dir, no_plot, fail)
        else:
            status = _run(scene, scene_path, out_dir, no_plot, rank, fail)
    except KeyboardInterrupt:
        return fail(interrupt.exit_status(), f"interrupted ({interrupt.description()}): the "
                    "unfinished solve wrote nothing; files already written are complete")
    if status == 0 and interrupt.requested():      # (after the last check: on this rank)
        return fail(interrupt.exit_status(), f"interrupted ({interrupt.description()}) after "
                    "the last solve: every file of this run is written and complete")
    return _unused_options_status(status, cfg.allow_unused, fail)


UNUSED_OPTIONS = 5
"""Exit status of a run that wrote its results but left a PETSc option unread."""


def _unused_options_status(status: int, allowed: bool, fail) -> int:
    """The exit status after a run: :data:`UNUSED_OPTIONS` instead of 0 when a PETSc option
    given was never read (``options.unused``; ``-ngf_allow_unused`` keeps 0, with the
    warning), the status unchanged otherwise (the warning beside it)."""
    from mpi4py import MPI

    from .options import unused
    left = MPI.COMM_WORLD.bcast(unused(), root=0)
    if not left:
        return status
    what = (f"PETSc never read {', '.join(left)} (a misspelling, or an option of a path "
            "this run did not take)")
    if status != 0 or allowed:
        if MPI.COMM_WORLD.Get_rank() == 0:
            print(f"ngfpetsc: warning: {what}", file=sys.stderr)
        return status
    return fail(UNUSED_OPTIONS, f"{what}; the results are written (-ngf_allow_unused accepts "
                                "it with exit status 0)")


def _run(scene, scene_path, out_dir: Path, no_plot: bool, rank: int, fail) -> int:
    """Solve the scene (or its sweep) and write the results; returns the exit status."""
    from petsc4py import PETSc

    from .scene import SceneError
    PETSc.Sys.Print(_header(scene, scene_path))
    sweep = scene.data.get("sweep")
    initial = None
    if scene.solver.get("initial"):
        from . import restart
        if sweep or scene.Q_star is not None:
            return fail(2, f"{restart.KEY}: starts a single run at a given angle; the points of "
                           "a sweep and the solves of flow-rate control start from each other")
        try:
            initial = restart.read(scene.solver["initial"])
        except SceneError as exc:
            return fail(2, str(exc))
    if sweep:
        return _run_sweep(scene, out_dir, no_plot, fail)
    return _run_single(scene, initial, out_dir, no_plot, rank, fail)


def _header(scene, scene_path) -> str:
    """The first line of a run: the scene, its grid, its control (a sweep: the swept key's
    values, not the base scene's), the walls and the ranks."""
    from petsc4py import PETSc
    control = (f"theta = {scene.theta_deg:g} deg" if scene.Q_star is None
               else f"target Q* = {scene.Q_star:g} (theta found by the solver)")
    sweep = scene.data.get("sweep")
    if sweep:
        values = ", ".join(f"{v:g}" if isinstance(v, (int, float)) else repr(v)
                           for v in sweep["values"])
        control = f"sweep {sweep['key']} = {values}"
    return (f"ngfpetsc: {scene_path}: W = {scene.geometry.W:g}, H = {scene.geometry.H:g}, "
            f"spacing = {scene.geometry.dx:g} x {scene.geometry.dz:g}, {control}, "
            f"walls = {scene.effects.walls}, {PETSc.COMM_WORLD.getSize()} rank(s)")


def _run_sweep(scene, out_dir: Path, no_plot: bool, fail) -> int:
    """A sweep (``sweep.run_sweep``): exit 3 when a point did not converge."""
    from petsc4py import PETSc

    from .scene import SceneError
    from .sweep import point_scenes, run_sweep
    sweep = scene.data["sweep"]
    try:
        point_scenes(scene)
    except SceneError as exc:
        return fail(2, str(exc))
    per_point, size = sweep.get("ranks_per_point"), PETSc.COMM_WORLD.getSize()
    if per_point and size % per_point:
        return fail(2, f"sweep.ranks_per_point = {per_point} does not divide the {size} "
                       "MPI ranks into whole groups")
    rows = run_sweep(scene, out_dir, plot=not no_plot)
    failed = [r for r in rows if not r.get("converged")]
    if failed:
        return fail(3, f"{len(failed)} of {len(rows)} sweep points did not converge "
                       f"(first: {failed[0]['value']!r}, {failed[0].get('reason')}); "
                       f"{out_dir / 'sweep.csv'} lists them with converged = false")
    return 0


def _run_single(scene, initial, out_dir: Path, no_plot: bool, rank: int, fail) -> int:
    """One solve (angle or flow-rate control, optionally from ``initial``), its files and
    its final lines; exit 2 for input PETSc refuses, 3 unconverged, 4 no steady flow."""
    from petsc4py import PETSc

    from .column import NoFlowError
    from .output import write_results
    from .solver import failure_message, solve
    try:
        if scene.Q_star is not None:
            from .flow_control import solve_flow_rate
            sol = solve_flow_rate(scene)
        else:
            sol = solve(scene, initial=initial)
    except NoFlowError as exc:
        return fail(4, str(exc))
    except ValueError as exc:   # e.g. a grid too small for the number of ranks
        return fail(2, str(exc))
    except PETSc.Error as exc:
        if exc.ierr == UNKNOWN_TYPE:      # -ksp_type foo: an option PETSc cannot use
            lines = [ln.split("] ", 1)[-1] for ln in str(exc).splitlines()]
            said = next((ln for ln in reversed(lines) if ln.startswith("Unable to find")),
                        lines[-1])
            return fail(2, f"PETSc: {said} (a misspelt -*_type value?)")
        raise
    from .error_estimate import attach
    sol = attach(sol, announce=True)
    summary = write_results(sol, out_dir, plot=not no_plot)
    if not sol.converged:
        return fail(3, f"{failure_message(sol)} ({out_dir / 'summary.json'} records it with "
                       "converged = false)")
    if rank == 0 and summary is not None:
        for line in _final_lines(sol, summary):
            print("ngfpetsc: " + line)
        print(f"ngfpetsc: wrote {out_dir}/")
    return 0


def _final_lines(sol, s: dict) -> list[str]:
    """What a converged run says at the end: the numbers, the error estimate, the stages, the
    flow-rate control's search, the dynamic form's integration."""
    from .solution import stage_summary, stages_done
    lam = f"{s['lambda']:.4g}" if s.get("lambda") else "n/a"
    h = f"{s['h_flow']:.4g}" if s.get("h_flow") else "n/a"
    levels = sol.levels or []
    its = sol.snes_its_total if levels else sol.snes_its
    done = stages_done(levels)
    given_up = len(levels) - len(done)
    over = f" over {len(done)} stages" if len(done) > 1 else ""
    if given_up:
        over += f" (and {given_up} stage{'s' if given_up > 1 else ''} of attempts given up)"
    lines = [f"converged (pointwise error {sol.pointwise_error:.1e}) in {its} Newton "
             f"iterations{over}, {sol.wall_time_s:.2f} s: Q* = {s['Q_star']:.6g}, "
             f"v_max = {s['v_max']:.6g}, h = {h}, lambda = {lam}"]
    if sol.error_estimate:
        lines.append(_estimate_line(sol.error_estimate))
    if levels:
        lines.append("stages: " + stage_summary(levels))
    if sol.control:
        c = sol.control
        lines.append(f"flow-rate control: theta = {c['theta_deg']:.6f} deg gives Q* = "
                     f"{s['Q_star']:.6g} (target {c['Q_star_target']:g}) after "
                     f"{c['iterations']} solves ({c['solves_on_scene_grid']} on the scene's "
                     f"grid), {c['snes_its_total']} Newton iterations, "
                     f"{c['wall_time_s']:.2f} s in all")
    if sol.dynamic:
        d = sol.dynamic
        total = "" if d["t_total_over_t0"] == d["t_end_over_t0"] else \
            f" (t = {d['t_total_over_t0']:g} t_0 since the steady start)"
        rel = d["steady_form"]["Q_star_relative_difference"]
        versus = "" if rel is None else (
            f"; Q* differs from the steady form's {d['steady_form']['Q_star']:.6g} by "
            f"{100 * rel:+.2f} %")
        lines.append(f"dynamic form: {d['steps']} TS steps over {d['t_end_over_t0']:g} "
                     f"t_0{total} ({d['wall_time_s']:.2f} s), final |t_0 dln g/dt| = "
                     f"{d['rate_max']:.1e}{versus}")
    return lines


def _estimate_line(est: dict) -> str:
    """The final line's error estimate: ``Q* = 11.5352 +- 0.0007 (GCI, order 2 design, ...)``."""
    from .error_estimate import plus_minus
    if "unavailable" in est:
        return f"error estimate: unavailable ({est['unavailable']})"
    parts = []
    for key, name in (("Q_star", "Q*"), ("v_max", "v_max"), ("h_flow", "h"),
                      ("lambda", "lambda"), ("stick_depth", "stick depth")):
        rec = est.get(key)
        if rec:                                  # rec["values"][0]: the scene grid's value
            parts.append(f"{name} = {plus_minus(rec['values'][0], rec)} (order "
                         f"{rec['order']:.2g} {rec['order_source']})")
    grids = ", ".join(f"{sp[0]:g}" for sp in est["spacings"])
    return f"grid error (GCI over {grids} d): " + "; ".join(parts)


if __name__ == "__main__":
    sys.exit(main())
