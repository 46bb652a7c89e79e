"""Shared helpers: scenes in code, gathered solutions, and running the command line."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))


def scene(W=4.0, H=5.0, spacing=0.5, theta=28.0, walls="friction", mu_w=0.32, **sections):
    """A validated scene from keyword arguments (sections given as dicts)."""
    from ngfpetsc.scene import scene_from_dict
    d = {"geometry": {"W": W, "H": H, "spacing": spacing}, "control": {"theta_deg": theta},
         "effects": {"walls": walls}}
    if walls == "friction":
        d["effects"]["mu_w"] = mu_w
    for name, values in sections.items():
        d.setdefault(name, {}).update(values)
    return scene_from_dict(d)


def load_script(path):
    """A script under runs/ imported from its file (``path`` relative to the repository or
    absolute), with its own directory on ``sys.path`` while it loads, for its sibling modules.
    Its ``if __name__ == "__main__"`` part does not run."""
    import importlib.util
    path = ROOT / path
    sys.path.insert(0, str(path.parent))
    try:
        spec = importlib.util.spec_from_file_location(f"script_{path.stem}", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(path.parent))
    return module


@contextmanager
def petsc_options(values: dict):
    """PETSc options set for the length of a ``with`` block (deleted afterwards, also when
    the block raises)."""
    from petsc4py import PETSc
    opts = PETSc.Options()
    for k, v in values.items():
        opts.setValue(k, v)
    try:
        yield
    finally:
        for k in values:
            opts.delValue(k)


def solved(sc, **kw):
    """Solve and return (solution, u): u[j, i] = (v, g) gathered (g physical, not ln g)."""
    from ngfpetsc.output import gather_state
    from ngfpetsc.solver import solve
    sol = solve(sc, verbose=False, **kw)
    assert sol.converged, sol.reason
    return sol, gather_state(sol.grid, sol.X)


def key_numbers(sol, u):
    """The numbers two solvers of the same scene must agree on: Q* (a rectangle sum), v_max
    (the top row's maximum) and v_wall at z = 5 and 7 d."""
    from ngfpetsc.quantities import interp_x
    v = u[..., 0]
    gr = sol.grid
    v_wall = interp_x(gr.x, v, 1.0)
    return {"Q": v.sum() * gr.dz * gr.dx / gr.W, "v_max": v[0].max(),
            "v_wall_5": np.interp(5.0, gr.z, v_wall), "v_wall_7": np.interp(7.0, gr.z, v_wall)}


def observed_orders(errors):
    e = np.asarray(errors, dtype=float)
    return np.log2(e[:-1] / e[1:])


def cli_env():
    env = dict(os.environ)
    env.setdefault("MPLBACKEND", "Agg")
    if hasattr(os, "geteuid") and os.geteuid() == 0:
        env["OMPI_ALLOW_RUN_AS_ROOT"] = "1"
        env["OMPI_ALLOW_RUN_AS_ROOT_CONFIRM"] = "1"
    env["OMPI_MCA_rmaps_base_oversubscribe"] = "1"
    env.pop("PETSC_OPTIONS", None)
    return env


def run_cli(args, ranks=None, cwd=None, timeout=300):
    cmd = [sys.executable, "-m", "ngfpetsc", *args]
    if ranks is not None:
        mpiexec = shutil.which("mpiexec")
        if mpiexec is None:
            pytest.skip("mpiexec not available")
        cmd = [mpiexec, "-n", str(ranks), *cmd]
    return subprocess.run(cmd, capture_output=True, text=True, env=cli_env(), cwd=cwd or ROOT,
                          timeout=timeout)


def read_summary(out_dir):
    return json.loads((Path(out_dir) / "summary.json").read_text())


SMALL_SCENE = """\
[geometry]
W = 6.0
H = 8.0
spacing = 0.25

[effects]
walls = "friction"
mu_w = 0.32

[control]
theta_deg = 28.0

[solver]
preset = "lu"
"""


@pytest.fixture
def small_scene(tmp_path):
    p = tmp_path / "small.toml"
    p.write_text(SMALL_SCENE)
    return p
