"""Pre-flight size check: unknowns and memory of a scene's finest grid, before anything is built.

The memory model is linear in the unknowns solved, with the peak resident memory per unknown
measured by the benchmark (``runs/bench/results/bench.md``, W = 142, H = 140, the largest grid
each preset ran, one rank), plus the interpreter's baseline. LU's fill grows faster than
linearly, so the estimate is a lower bound for it above the measured size. The check only
refuses a run whose estimate exceeds the machine's physical memory; ``-ngf_skip_size_check``
runs it anyway.
"""
from __future__ import annotations

import os

from .grid import half_width, node_columns

BASELINE_BYTES = 0.2e9          # python, numpy, PETSc, MPI: about 150 to 200 MB per rank
BYTES_PER_UNKNOWN = {"lu": 9.0e3, "lu_petsc": 9.0e3, "mg": 4.5e3}
"""Measured (``runs/bench/results/bench.md``, one rank): mg 4379 MB at 1274560 unknowns
(0.125 d, 3.4 kB each) and 1178 MB at 319200 (0.25 d); lu 2225 MB at 319200 (7.0 kB each,
growing with the size). Rounded up; presets not listed use the mg figure."""


def unknowns(scene) -> int:
    """Unknowns solved on the scene's finest grid (2 per node, the half width when mirrored)."""
    g = scene.geometry
    nx, nz = int(round(g.W / g.dx)), int(round(g.H / g.dz))
    return 2 * node_columns(nx, half_width(g.symmetry, g.W, g.dx)) * nz


def estimate_bytes(scene, ranks: int) -> float:
    """Estimated peak memory of the whole run (all ranks) in bytes."""
    per = BYTES_PER_UNKNOWN.get(scene.solver["preset"], BYTES_PER_UNKNOWN["mg"])
    return unknowns(scene) * per + ranks * BASELINE_BYTES


def physical_memory() -> float | None:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def too_big(scene, ranks: int) -> str | None:
    """A one-line refusal when the run cannot fit this machine's memory, else None."""
    need, have = estimate_bytes(scene, ranks), physical_memory()
    if have is None or need <= have:
        return None
    return (f"geometry: {unknowns(scene):.2g} unknowns need about {_size(need)} with preset "
            f"{scene.solver['preset']!r} ({ranks} rank(s)); this machine has {_size(have)} "
            "(-ngf_skip_size_check runs it anyway)")


def _size(b: float) -> str:
    for unit, f in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if b >= f:
            return f"{b / f:.3g} {unit}"
    return f"{b:.0f} B"
