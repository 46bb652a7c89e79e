"""Measurements to calibrate against: the CSV files of a scene's ``fit.data``.

A file's header says what it holds (one kind per file; columns in any order):

==================================  ========================================================
columns                             measurement
==================================  ========================================================
``theta_deg, Q_star [, sigma]``     a flow curve: the flow rate Q* at each angle
``theta_deg, z, v_wall [, sigma]``  velocity profiles v_wall(z) at x = 1 d from the wall
``theta_deg, x, v_surf [, sigma]``  surface-velocity profiles v_surf(x)
==================================  ========================================================

(Q*, v, x, z dimensionless as in ``ngfpetsc.quantities``.) ``sigma`` is the standard error of
the measured value, in its units. Each datum gives one residual of the misfit
(``ngfpetsc.fit``):

* Q*: ``r = (Q_model - Q_data) / sigma``, with sigma = Q_data without a sigma column: the
  relative error, so that a flow curve spanning two decades of Q* weighs every angle alike;
* profiles: ``r = (ln v_model - ln v_data) / (sigma / v_data)``, with sigma / v_data = 1
  without a sigma column: in ln v, because a profile spans decades (the creeping tail), and
  the relative error sigma / v_data is the standard error of ln v to first order.
"""
from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

from .scene import SceneError

KINDS = {   # measured column: the columns a file of that kind has besides it
    "Q_star": ("theta_deg",),
    "v_wall": ("theta_deg", "z"),
    "v_surf": ("theta_deg", "x"),
}


@dataclass
class Observation:
    """One measured value: its kind, angle, position (z for v_wall, x for v_surf, None for
    Q*), value, and the standard error of its residual (1 for a relative one)."""
    kind: str
    theta_deg: float
    position: float | None
    value: float
    sigma: float          # of the residual's numerator: Q* in Q* units, profiles in ln v
    source: str = ""


@dataclass
class FitData:
    """Every observation of a fit, grouped by angle (each angle is one forward solve)."""
    observations: list[Observation] = field(default_factory=list)

    @property
    def angles(self) -> list[float]:
        """The distinct angles, ascending (the order of the forward solves: each warm-starts
        the next)."""
        return sorted({o.theta_deg for o in self.observations})

    def at(self, theta_deg: float) -> list[int]:
        """Indices of the observations at ``theta_deg``."""
        return [k for k, o in enumerate(self.observations) if o.theta_deg == theta_deg]

    def kinds(self) -> list[str]:
        return sorted({o.kind for o in self.observations})


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SceneError(f"{where}: not a number ({text!r})") from None
    if not math.isfinite(value):
        raise SceneError(f"{where}: must be finite (got {text!r})")
    return value


def read_file(path: Path, name: str | None = None) -> list[Observation]:
    """The observations of one CSV file (``name``: how errors refer to it)."""
    name = name or str(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SceneError(f"fit.data: cannot read {name} ({exc.strerror})") from None
    rows = list(csv.reader(line for line in text.splitlines()
                           if line.strip() and not line.lstrip().startswith("#")))
    if not rows:
        raise SceneError(f"fit.data: {name} is empty")
    header = [h.strip() for h in rows[0]]
    measured = [h for h in header if h in KINDS]
    if len(measured) != 1:
        raise SceneError(f"fit.data: {name}: the header {','.join(header)!r} must name exactly "
                         f"one measured column of {', '.join(KINDS)}")
    kind = measured[0]
    needed = KINDS[kind] + (kind,)
    allowed = set(needed) | {"sigma"}
    for h in header:
        if h not in allowed:
            raise SceneError(f"fit.data: {name}: unknown column {h!r} (a {kind} file has "
                             f"{', '.join(needed)} and optionally sigma)")
    for h in needed:
        if h not in header:
            raise SceneError(f"fit.data: {name}: a {kind} file needs the column {h!r}")
    if len(set(header)) != len(header):
        raise SceneError(f"fit.data: {name}: a column is named twice")
    col = {h: k for k, h in enumerate(header)}
    out = []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(header):
            raise SceneError(f"fit.data: {name}, line {n}: {len(row)} values for "
                             f"{len(header)} columns")
        val = {h: _number(row[col[h]].strip(), f"fit.data: {name}, line {n}, {h}")
               for h in header}
        value = val[kind]
        if value <= 0:
            raise SceneError(f"fit.data: {name}, line {n}: {kind} must be > 0 (got {value:g}): "
                             "the misfit is relative (Q*) or in ln v (profiles)")
        if not 0.0 < val["theta_deg"] < 90.0:
            raise SceneError(f"fit.data: {name}, line {n}: theta_deg must lie in (0, 90)")
        if "sigma" in val and val["sigma"] <= 0:
            raise SceneError(f"fit.data: {name}, line {n}: sigma must be > 0")
        if kind == "Q_star":
            sigma = val.get("sigma", value)
        else:
            sigma = val["sigma"] / value if "sigma" in val else 1.0
        position = None if kind == "Q_star" else val[KINDS[kind][1]]
        out.append(Observation(kind, val["theta_deg"], position, value, sigma, name))
    if not out:
        raise SceneError(f"fit.data: {name} has a header but no data")
    return out


def read(files, base: Path) -> FitData:
    """The observations of ``fit.data`` (one name or a list), paths relative to ``base``."""
    names = [files] if isinstance(files, str) else list(files)
    obs = []
    for name in names:
        path = Path(name) if Path(name).is_absolute() else base / name
        obs += read_file(path, name)
    seen = {}
    for o in obs:
        key = (o.kind, o.theta_deg, o.position)
        if key in seen:
            raise SceneError(f"fit.data: {o.kind} at theta_deg = {o.theta_deg:g}"
                             + (f", {KINDS[o.kind][1]} = {o.position:g}" if o.position is not None
                                else "") + f" is given twice ({seen[key]} and {o.source})")
        seen[key] = o.source
    return FitData(obs)
