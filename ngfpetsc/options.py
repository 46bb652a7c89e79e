"""PETSc options: presets as data, layered in one direction.

Precedence (lowest first): ``BASE`` < ``PRESETS[scene.solver.preset]`` < ``scene.solver.options``
< the command line / PETSC_OPTIONS. Only keys absent from the database are filled in, so the user
always wins, and :class:`OptionsScope` removes what it inserted when the solve is done.

ngfpetsc's own options (``-ngf_*``, shown by ``-help``) are not layered here: they are read
once per solve into a frozen configuration (``ngfpetsc.config``).
"""
from __future__ import annotations

from petsc4py import PETSc

BASE = {
    "snes_linesearch_type": "basic",   # the step length comes from the pre-check's merit search
    "snes_max_funcs": 100000,
}

from .presets import PRESETS  # noqa: E402  (data; re-exported)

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
