"""Results: gather a solution on rank 0, compute the reported quantities, write files atomically.

Files in the output directory (each written to a temporary name in the same directory and then
renamed, so a crash never leaves a half-written file under the final name):

* ``summary.json``  - scalars, wall stick/slip, solver record, the scene as run, PETSc options;
* ``fields.h5``     - datasets x, z, v, g, mu (``v[j, i]`` at ``(x[i], z[j])``) and group
  ``profiles`` (z, v_wall, v_center, x, v_surf; v_surf is extrapolated to z = 0);
* ``fields.xdmf`` + ``fields_mesh.h5`` - the same fields on a quad mesh for ParaView (XDMF 3
  with named datasets); points are (x, -z, 0) so that the free surface is on top;
* ``flow.png``      - v contours and v_wall(z) in linear and semi-log axes.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
from contextlib import contextmanager
from pathlib import Path

import numpy as np
from petsc4py import PETSc

from . import parallel, provenance, wall_friction
from . import quantities as qty
from .grid import G, V, gather_fields
from .rheology import pressure
from .wall_laws import kind_of

RESULT_FILES = ("fields.h5", "fields.xdmf", "fields_mesh.h5", "flow.png")
SWEEP_OUTPUTS = ("sweep.json", "sweep.csv", "points")
"""What a sweep writes into its directory (``ngfpetsc.sweep``)."""


FIT_OUTPUTS = ("fit.json", "fit.png")
"""What a calibration writes into its directory (``ngfpetsc.fit``)."""


def clear_other_kind(out_dir: Path, sweep: bool = False, fit: bool = False):
    """A directory holds one run's outputs, whatever kind: before a sweep writes into it, a
    single run's files go (summary.json and ``RESULT_FILES``) and a fit's (``FIT_OUTPUTS``);
    before a single run, a sweep's table and point directories (``SWEEP_OUTPUTS``) and a
    fit's; before a fit, both of the others. Rank 0 only."""
    import shutil
    single = ("summary.json",) + RESULT_FILES
    names = (single + SWEEP_OUTPUTS if fit else
             single + FIT_OUTPUTS if sweep else SWEEP_OUTPUTS + FIT_OUTPUTS)
    for name in names:
        path = Path(out_dir) / name
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink(missing_ok=True)
SURFACE_NOTE = "v_surf is v at z = 0, extrapolated from the two top node rows (second order)"


def gather(grid, vec: PETSc.Vec):
    """A DMDA vector as a rank-0 full-width array (nz, nx + 1, 2) (None on other ranks)."""
    return grid.gather(vec)


def gather_state(grid, X: PETSc.Vec):
    """(nz, nx + 1, 2) array of the physical fields [v, g] on rank 0 (from the stored ell, ln g)."""
    return gather_fields(grid, X)


def collect(sol) -> dict | None:
    """Everything the outputs need, on rank 0 (None elsewhere). Collective."""
    gr, sc = sol.grid, sol.scene
    rank = gr.da.getComm().getRank()
    if sol.static:
        if rank:
            return None
        zero = np.zeros((gr.nz, gr.nx + 1))
        u, mu, Rv = np.stack([zero, zero], axis=-1), zero, zero
    else:
        u = gather_state(gr, sol.X)
        D = sol.problem.fields(sol.X)
        d = gather(gr, D)
        D.destroy()
        if rank:
            return None
        mu, Rv = d[..., 0], d[..., 1]
    x, z = gr.x, gr.z
    v, g = u[..., V], u[..., G]
    window = sc.output.get("lambda_window")
    # a static layer (v = 0) has the same keys, zeros and no tail to fit
    scal, prof = qty.summarize(x, z, gr.dz, gr.H, v, mu, sc.material.mu_s, window,
                               creeping_tail=sc.effects.rheology != "local" and not sol.static)
    walls = None
    if kind_of(sc.effects.walls).stick_slip and not sol.static:
        P = pressure(sc.material.phi, sc.theta, z)
        delta = sol.problem.wall_slip_delta if sol.problem is not None else 0.0
        law = wall_friction.law_of(sc.effects)
        walls = {side: qty.wall_state(z, v[:, i], wall_friction.unused_friction(
                     law, v[:, i], Rv[:, i], P, gr.dz, delta), P, delta)
                 for side, i in (("left", 0), ("right", gr.nx))}
    bounds = {
        "min_v": float(v.min()),
        "min_g": float(g.min()),
        "max_mu_over_mu2": float(mu.max() / sc.material.mu_2),
        "finite": bool(np.all(np.isfinite(u))),
    }
    return {"x": x, "z": z, "v": v, "g": g, "mu": mu, "scalars": scal, "profiles": prof,
            "walls": walls, "bounds": bounds}


def summary_dict(sol, data: dict) -> dict:
    """The summary.json record. For an unconverged solve every physical quantity is null (the
    last iterate is not a result; its numbers can be anything), only the solver record stays;
    the dynamic form's state at t_end is a result even when it is not steady yet
    (``Solution.state_is_result``: converged false, the quantities of that transient)."""
    sc, gr = sol.scene, sol.grid
    s = dict(data["scalars"])
    walls, bounds = data["walls"], data["bounds"]
    if not sol.state_is_result:
        s = {k: None for k in s}
        walls = None
        bounds = None
    s.update({
        "theta_deg": sc.theta_deg,
        "W": gr.W, "H": gr.H, "spacing": [gr.dx, gr.dz],
        "surface_note": SURFACE_NOTE,
        "walls": walls,
        "bounds": bounds,
        "solver": {
            "converged": bool(sol.converged), "reason": sol.reason,
            "snes_its": int(sol.snes_its), "ksp_its": int(sol.ksp_its),
            "wall_time_s": float(sol.wall_time_s), "n_ranks": gr.da.getComm().getSize(),
            "dofs": gr.dofs, "pointwise_error": float(sol.pointwise_error),
            "continuation": sol.continuation,
            "snes_its_total": int(sol.snes_its_total), "ksp_its_total": int(sol.ksp_its_total),
            "levels": sol.levels,
            "phases": sol.phases,
            "peak_rss_mb_per_rank": round(float(data.get("peak_rss_mb", 0.0)), 1),
        },
        "error_estimate": sol.error_estimate,
        "dynamic_form": sol.dynamic,
        "control": sol.control,
        "code": provenance.code(),
        "scene": sc.data,
        "petsc_options": sol.options,
    })
    return s


@contextmanager
def atomic_path(path: Path, suffix: str = ""):
    """Yield a temporary path next to ``path``; rename it onto ``path`` only on success."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix or path.suffix,
                               dir=path.parent)
    os.close(fd)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)   # mkstemp makes 0600; results are ordinary files
    try:
        yield Path(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_text_atomic(path: Path, text: str) -> None:
    """``text`` into ``path`` whole or not at all (:func:`atomic_path`)."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json_and_markdown(directory: Path, stem: str, data, md: str, indent: int = 1):
    """``<stem>.json`` from ``data`` and ``<stem>.md`` from ``md`` in ``directory``, each
    atomically: the result files of a study (runs/)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    write_text_atomic(directory / f"{stem}.json", json.dumps(data, indent=indent) + "\n")
    write_text_atomic(directory / f"{stem}.md", md)


def savefig(fig, path: Path, dpi: int = 110):
    """Write a matplotlib figure atomically (an interrupted run never leaves a truncated PNG)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi, format="png")


def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o))


def _finite(o):
    """Non-finite floats become null (JSON has no NaN); everything else unchanged."""
    if isinstance(o, dict):
        return {k: _finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v) for v in o]
    if isinstance(o, (float, np.floating)) and not math.isfinite(o):
        return None
    return o


def write_summary(path: Path, summary: dict):
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(_finite(summary), indent=2, default=_json_default,
                                  allow_nan=False) + "\n")


UNITS = ("lengths in d (the grain diameter); v in sqrt(G d); g in sqrt(G / d); mu, Q*, "
         "P / (rho_s G d) dimensionless; z is the depth below the free surface")


def file_attributes(sol) -> dict:
    """What identifies a fields file: the scene (as TOML text), the case, the units, the code
    (``provenance.code``) and PETSc's version."""
    from .scene import to_toml
    sc, gr = sol.scene, sol.grid
    attrs = {"scene_toml": to_toml(sc.data), "theta_deg": float(sc.theta_deg), "W": gr.W,
             "H": gr.H, "spacing": [gr.dx, gr.dz], "units": UNITS,
             "petsc_version": ".".join(str(v) for v in PETSc.Sys.getVersion())}
    code = provenance.code()
    attrs.update({"ngfpetsc_version": code["ngfpetsc_version"],
                  "source_sha256": code["source_sha256"]})
    if "commit" in code:
        attrs.update({"commit": code["commit"], "dirty": bool(code.get("dirty"))})
    return attrs


def write_fields(path: Path, data: dict, attrs: dict | None = None):
    import h5py
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            for k, val in (attrs or {}).items():
                f.attrs[k] = val
            for k in ("x", "z", "v", "g", "mu"):
                f.create_dataset(k, data=data[k])
            f["v"].attrs["layout"] = "v[j, i] at (x[i], z[j]); z = depth below the free surface"
            grp = f.create_group("profiles")
            for k, val in data["profiles"].items():
                grp.create_dataset(k, data=val)
            grp.attrs["v_wall"] = "v at x = 1 d (linear interpolation in x)"
            grp.attrs["v_center"] = "v at x = W/2"
            grp.attrs["v_surf"] = SURFACE_NOTE


XDMF = """<?xml version="1.0"?>
<Xdmf Version="3.0">
  <Domain>
    <Grid Name="heap_flow" GridType="Uniform">
      <Topology TopologyType="Quadrilateral" NumberOfElements="{cells}">
        <DataItem Dimensions="{cells} 4" NumberType="Int" Precision="8" \
Format="HDF">{h5}:/quads</DataItem>
      </Topology>
      <Geometry GeometryType="XYZ">
        <DataItem Dimensions="{points} 3" NumberType="Float" Precision="8" \
Format="HDF">{h5}:/points</DataItem>
      </Geometry>
{attributes}
    </Grid>
  </Domain>
</Xdmf>
"""
XDMF_ATTRIBUTE = """      <Attribute Name="{name}" AttributeType="Scalar" Center="Node">
        <DataItem Dimensions="{points}" NumberType="Float" Precision="8" \
Format="HDF">{h5}:/{name}</DataItem>
      </Attribute>"""


def write_xdmf(path: Path, data: dict):
    """fields.xdmf + fields_mesh.h5 for ParaView: the nodes as points (x, -z, 0) (the free
    surface on top), the cells between them as quadrilaterals, v, g and mu at the points, each
    dataset under its own name (``/points``, ``/quads``, ``/v``, ``/g``, ``/mu``). Each file is
    complete before it is renamed into place."""
    import h5py
    x, z = data["x"], data["z"]
    nx, nz = x.size, z.size
    X, Z = np.meshgrid(x, z)
    points = np.column_stack([X.ravel(), -Z.ravel(), np.zeros(X.size)])
    idx = np.arange(nx * nz).reshape(nz, nx)
    quads = np.column_stack([idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(),
                             idx[1:, 1:].ravel(), idx[1:, :-1].ravel()]).astype(np.int64)
    h5_name = "fields_mesh.h5"
    with atomic_path(path.parent / h5_name) as tmp:
        with h5py.File(tmp, "w") as f:
            f.create_dataset("points", data=points)
            f.create_dataset("quads", data=quads)
            for k in ("v", "g", "mu"):
                f.create_dataset(k, data=np.asarray(data[k], dtype=float).ravel())
    attributes = "\n".join(XDMF_ATTRIBUTE.format(name=k, points=points.shape[0], h5=h5_name)
                           for k in ("v", "g", "mu"))
    with atomic_path(path) as tmp:
        tmp.write_text(XDMF.format(cells=quads.shape[0], points=points.shape[0], h5=h5_name,
                                   attributes=attributes))


def write_results(sol, out_dir: Path, plot: bool = True,
                  sweep_point: bool = False) -> dict | None:
    """Collective: gather, then rank 0 writes every file the scene asks for (and removes a
    sweep's outputs from ``out_dir``, unless it is one of a sweep's point directories)."""
    comm = sol.grid.da.getComm().tompi4py()
    peak_mb = parallel.largest(comm, peak_rss_mib())
    data = collect(sol)
    if data is None:
        return None
    data["peak_rss_mb"] = peak_mb
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = summary_dict(sol, data)
    (out_dir / "summary.json").unlink(missing_ok=True)  # the old set is no longer complete
    if not sweep_point:          # a sweep's point directory is the sweep's own
        clear_other_kind(out_dir, sweep=False)
    opts = sol.scene.output
    if not sol.state_is_result:   # no fields of an unconverged state: only the failure's record
        for name in RESULT_FILES:        # and nothing left from an older run beside it
            (out_dir / name).unlink(missing_ok=True)
        return _finish_summary(out_dir, summary, peak_mb)
    written = set()
    if opts.get("fields", True):
        write_fields(out_dir / "fields.h5", data, file_attributes(sol))
        written.add("fields.h5")
    if opts.get("xdmf", True):
        write_xdmf(out_dir / "fields.xdmf", data)
        written.update(("fields.xdmf", "fields_mesh.h5"))
    if plot and opts.get("plot", True):
        from .plotting import flow_figure
        with atomic_path(out_dir / "flow.png") as tmp:
            flow_figure(sol.scene, data, tmp)
        written.add("flow.png")
    for name in set(RESULT_FILES) - written:    # an earlier run's file is not this run's
        (out_dir / name).unlink(missing_ok=True)
    return _finish_summary(out_dir, summary, peak_mb)


def _finish_summary(out_dir: Path, summary: dict, peak_mb: float) -> dict:
    """Write summary.json, the run's last file (its presence means "complete"), with the peak
    memory up to now: the writing rank's includes the gathered fields and the files (W = 142,
    0.125 d on 2 ranks: 1472 MiB on rank 0 at exit where the solve's end gave 1460)."""
    summary["solver"]["peak_rss_mb_per_rank"] = round(max(peak_mb, peak_rss_mib()), 1)
    write_summary(out_dir / "summary.json", summary)
    return summary


def peak_rss_mib() -> float:
    """This process's peak resident memory so far, MiB (2^20 bytes; Linux reports KiB). On
    Linux a process started by Python's ``subprocess`` (or ``posix_spawn``) begins with its
    launcher's peak (they share the launcher's memory until exec); ranks started by ``mpiexec``
    do not."""
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
