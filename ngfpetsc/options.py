"""PETSc options: presets as data, layered in one direction.

Precedence (lowest first): ``BASE`` < ``PRESETS[scene.solver.preset]`` < ``scene.solver.options``
< the command line / PETSC_OPTIONS. Only keys absent from the database are filled in, so the user
always wins, and :class:`OptionsScope` removes what it inserted when the solve is done.

ngfpetsc's own options (shown by ``-help``) live under the ``-ngf_`` prefix.
"""
from __future__ import annotations

from petsc4py import PETSc

BASE = {
    "snes_linesearch_type": "basic",   # the step length comes from the pre-check's merit search
    "snes_max_funcs": 100000,
}

from .presets import PRESETS  # noqa: E402  (data; re-exported)

APP_OPTIONS = {
    "-ngf_pointwise_rtol <1e-9>": "converged when max_i |F_i| / (sum |terms of row i|) is below",
    "-ngf_max_it <300>": "Newton iterations allowed per solve, all phases (also -snes_max_it)",
    "-ngf_globalization <auto|newton|ptc>": "merit line search Newton, pseudo-transient, or both",
    "-ngf_ptc_dtau0 <10>": "first pseudo-time step, in units of the Jacobian diagonal (local law: 0.1)",
    "-ngf_eliminate_g <1>": "local law: put g on the root of its row after every step (0: off)",
    "-ngf_warm_ptc_dtau0 <1000>": "first pseudo-time step of a warm start (sweeps, flow-rate control)",
    "-ngf_ptc_power <2>": "SER exponent: dtau grows like (residual ratio)^power",
    "-ngf_continuation <auto|none>": "continuation in theta when a direct solve fails",
    "-ngf_depth_continuation <auto|always|none>": "solve shallower layers first (auto: deep static bulk)",
    "-ngf_grid_sequence <auto|none>": "solve coarser grids first and interpolate (auto)",
    "-ngf_precheck_monitor": "print the step lengths chosen by the pre-check (domain, merit)",
    "-ngf_linesearch <merit|scaled|none>": "pre-check backtracking: Armijo on the row-scaled or the plain norm (merit), the row-scaled alone (scaled), none (PETSc's own)",
    "-ngf_quiet": "do not print the Newton progress lines",
    "-ngf_skip_size_check": "run even when the memory estimate exceeds this machine's memory",
}


def mark_app_options_used() -> None:
    """Query every ``-ngf_*`` option once, so that ``-options_left`` never reports one of ours
    as unused merely because this run took a path that does not read it."""
    opts = PETSc.Options()
    for key in APP_OPTIONS:
        opts.hasName(key.split()[0].lstrip("-"))


def help_text() -> str:
    lines = ["ngfpetsc options (scene keys solver.* give the same; the command line wins):"]
    lines += [f"  {k:34s} {v}" for k, v in APP_OPTIONS.items()]
    lines += ["  presets (solver.preset): " + ", ".join(PRESETS)]
    return "\n".join(lines)


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)


class OptionsScope:
    """Insert default options for one solve and remove exactly those afterwards."""

    def __init__(self, *layers: dict, prefix: str = ""):
        self.opts = PETSc.Options()
        self.prefix = prefix
        merged: dict = {}
        for layer in layers:
            merged.update({k.lstrip("-"): v for k, v in layer.items()})
        self.merged = merged
        self.inserted: list[str] = []

    def __enter__(self):
        for key, value in self.merged.items():
            name = self.prefix + key
            if not self.opts.hasName(name):
                self.opts.setValue(name, _fmt(value))
                self.inserted.append(name)
        return self

    def __exit__(self, *exc):
        for name in self.inserted:
            self.opts.delValue(name)
        return False

    def in_force(self) -> dict:
        """The options database as the solve saw it (strings)."""
        return dict(self.opts.getAll())


def preset(name: str) -> dict:
    try:
        return PRESETS[name]
    except KeyError:
        from .scene import SceneError
        raise SceneError(f"solver.preset: unknown preset {name!r} (known: {', '.join(PRESETS)})") from None
