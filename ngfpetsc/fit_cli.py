"""``ngfpetsc fit SCENE.toml``: read the [fit] table and its data, run the fit, write
fit.json and fit.png, print the outcome. Exit status: 0 converged; 2 bad input (one line
naming the key, file or column); 3 the fit failed (a forward solve, or TAO did not converge),
the best point so far written; 130 Ctrl-C (143 SIGTERM), the best point so far written."""
from __future__ import annotations

from pathlib import Path


def run_fit_command(scene, scene_path: str, out_dir: Path, no_plot: bool, fail) -> int:
    from petsc4py import PETSc

    from . import interrupt
    from .fit import FitInterrupted, run_fit, setup_from_scene
    from .fit_output import write_fit
    from .scene import SceneError
    rank = PETSc.COMM_WORLD.getRank()
    try:
        setup = setup_from_scene(scene, Path(scene_path).resolve().parent)
    except SceneError as exc:
        return fail(2, str(exc))
    d = setup.data
    per, size = setup.ranks_per_angle, PETSc.COMM_WORLD.getSize()
    if per and size % per:
        return fail(2, f"fit.ranks_per_angle = {per} does not divide the {size} MPI ranks "
                       "into whole groups")
    PETSc.Sys.Print(f"ngfpetsc: fit {scene_path}: {', '.join(setup.keys)} to "
                    f"{len(d.observations)} data ({', '.join(d.kinds())}) at {len(d.angles)} "
                    f"angles, W = {scene.geometry.W:g}, H = {scene.geometry.H:g}, spacing = "
                    f"{scene.geometry.dx:g} x {scene.geometry.dz:g}, "
                    f"{size} rank(s)"
                    + (f" in {size // per} groups of {per}, each a block of the angles"
                       if per and size // per > 1 else ""))
    interrupted = False
    try:
        res = run_fit(setup, comm=PETSc.COMM_WORLD)
    except FitInterrupted as exc:
        res, interrupted = exc.args[0], True
    summary = write_fit(res, out_dir, plot=not no_plot) if rank == 0 else None
    line = ", ".join(
        f"{k} = {v:.6g}" + (f" +- {e:.2g}" if e is not None else "")
        for k, v, e in zip(setup.keys, res.p,
                           res.stderr if res.stderr is not None else [None] * len(setup.keys)))
    if interrupted:
        return fail(interrupt.exit_status(),
                    f"interrupted ({interrupt.description()}) after {res.forward_solves} "
                    f"forward solves; the best point so far ({line}, misfit {res.misfit:.4g}) "
                    f"is in {out_dir / 'fit.json'}")
    if res.failure:
        return fail(3, f"the fit stopped: {res.failure}; the best point so far ({line}, misfit "
                       f"{res.misfit:.4g}) is in {out_dir / 'fit.json'}")
    if not res.converged:
        return fail(3, f"TAO did not converge ({res.reason} after {res.iterations} iterations); "
                       f"the best point ({line}, misfit {res.misfit:.4g}) is in "
                       f"{out_dir / 'fit.json'}")
    if rank == 0 and summary is not None:
        print(f"ngfpetsc: fitted {line} (misfit {res.misfit:.4g}, TAO {res.tao_type} "
              f"{res.reason} after {res.iterations} iterations, {res.forward_solves} forward "
              f"solves, {res.wall_time_s:.1f} s)")
        print(f"ngfpetsc: wrote {out_dir}/")
    return 0
