"""Starting a solve from an earlier run's results (``--initial DIR``, ``solver.initial``).

An earlier run's directory holds the converged fields v(x, z) and g(x, z) on its whole width
(``fields.h5``, written by ``ngfpetsc.output``) and its record (``summary.json``). They start
a new solve as follows (``ngfpetsc.solver.solve(initial=...)``):

* the same nodes (same W, H and spacing): the stored unknowns (ell, ln g) of those fields are
  the start, as a warm start of a sweep is (``Strategy.warm_start``);
* another spacing (same W and H): the fields stand for a coarser (or finer) level of a grid
  sequence, interpolated to the scene's grid by ``sequencing.prolong`` exactly as a level of
  the sequence would be;
* the dynamic form: the time integration continues from the saved state (no steady solve
  first); its record counts the time of the earlier runs too.

Only W and H must agree; the angle, the material and the walls may differ (a neighbouring
angle is the usual warm start).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from petsc4py import PETSc

from .grid import G, V, state_from_fields
from .scene import Scene, SceneError

KEY = "solver.initial"


@dataclass(frozen=True)
class SavedRun:
    """The fields and record of an earlier run (full width, ``v[j, i]`` at ``(x[i], z[j])``)."""

    path: Path
    x: np.ndarray
    z: np.ndarray
    v: np.ndarray
    g: np.ndarray
    summary: dict

    @property
    def W(self) -> float:
        return float(self.x[-1])

    @property
    def dx(self) -> float:
        return float(self.x[1] - self.x[0])

    @property
    def dz(self) -> float:
        return float(self.z[1] - self.z[0]) if self.z.size > 1 else 2.0 * float(self.z[0])

    @property
    def H(self) -> float:
        return float(self.z[-1]) + 0.5 * self.dz

    @property
    def dynamic_time(self) -> float:
        """The time t / t_0 the saved dynamic state has reached over all its runs (0 for a
        steady-form result)."""
        d = self.summary.get("dynamic_form") or {}
        return float(d.get("t_total_over_t0", d.get("t_end_over_t0", 0.0)))


def read(path: str | Path) -> SavedRun:
    """The run saved in directory ``path``; :class:`SceneError` naming ``solver.initial`` when
    it is not a complete converged run's directory."""
    import json

    import h5py
    path = Path(path)
    fields, summary = path / "fields.h5", path / "summary.json"
    if not path.is_dir():
        raise SceneError(f"{KEY}: {path} is not a directory (give an earlier run's output "
                         "directory)")
    if not summary.is_file():
        raise SceneError(f"{KEY}: {path} holds no summary.json (not a finished run's directory"
                         "; a sweep's points are in its points/ subdirectories)")
    record = json.loads(summary.read_text())
    transient = (record.get("dynamic_form") or {}).get("reached_t_end", False)
    if not (record.get("solver", {}).get("converged", False) or transient):
        raise SceneError(f"{KEY}: the run in {path} did not converge: its state is no start")
    if not fields.is_file():
        raise SceneError(f"{KEY}: {path} holds no fields.h5 (that run had output.fields = "
                         "false)")
    with h5py.File(fields, "r") as f:
        try:
            x, z, v, g = (np.asarray(f[k][...], dtype=float) for k in ("x", "z", "v", "g"))
        except KeyError as exc:
            raise SceneError(f"{KEY}: {fields} lacks the dataset {exc}") from None
    if v.shape != (z.size, x.size) or g.shape != v.shape or x.size < 2:
        raise SceneError(f"{KEY}: {fields}: v and g must be (z, x) = ({z.size}, {x.size}) "
                         f"arrays, found {v.shape} and {g.shape}")
    if not (np.all(np.isfinite(v)) and np.all(g > 0.0)):
        raise SceneError(f"{KEY}: {fields}: v is not finite or g is not positive everywhere")
    return SavedRun(path=path, x=x, z=z, v=v, g=g, summary=record)


def check(saved: SavedRun, scene: Scene) -> None:
    """:class:`SceneError` unless the saved run has the scene's width and depth."""
    geo = scene.geometry
    for name, have, want in (("W", saved.W, geo.W), ("H", saved.H, geo.H)):
        if abs(have - want) > 1e-9 * max(1.0, want):
            raise SceneError(f"{KEY}: the run in {saved.path} has {name} = {have:g}, the scene "
                             f"{name} = {want:g}: a start must have the scene's W and H")


def same_nodes(saved: SavedRun, grid) -> bool:
    """Whether the saved fields sit on the nodes of ``grid``."""
    return (saved.x.size == grid.x.size and saved.z.size == grid.z.size
            and np.allclose(saved.x, grid.x, rtol=0, atol=1e-9)
            and np.allclose(saved.z, grid.z, rtol=0, atol=1e-9))


def state_on(saved: SavedRun, grid) -> PETSc.Vec:
    """The saved fields as the stored unknowns (ell, ln g) of a global vector of ``grid``,
    whose nodes they must sit on (:func:`same_nodes`); a mirrored grid takes the left half."""
    X = grid.da.createGlobalVec()
    (xs, ys), (xm, ym) = grid.da.getCorners()
    a = X.getArray().reshape(ym, xm, 2)
    block = (slice(ys, ys + ym), slice(xs, xs + xm))
    a[..., V], a[..., G] = state_from_fields(saved.v[block], saved.g[block])
    return X
