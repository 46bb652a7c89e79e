"""PETSc options: presets as data, layered in one direction.

Precedence (lowest first): ``BASE`` < ``PRESETS[scene.solver.preset]`` < ``scene.solver.options``
< the command line / PETSC_OPTIONS. Only keys absent from the database are filled in, so the user
always wins, and :class:`OptionsScope` removes what it inserted when the solve is done.

Every SNES run has the options prefix of its role (:data:`ROLE_PREFIXES`): ``-snes_monitor``
applies to every run, ``-coarse_snes_monitor`` only to the coarser grid levels. Within a
prefixed run the precedence is the same, with the command line's prefixed options above its
unprefixed ones (:meth:`OptionsScope.__enter__` copies the unprefixed solver options under
the prefix, where the prefixed key is absent).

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

ROLE_PREFIXES = {
    "scene": "",                     # the scene's own grid (and the last step of a continuation)
    "coarse": "coarse_",             # grid levels and depths before it (grid sequencing)
    "continuation": "continuation_", # the steps of the continuation in theta and in local_eps
    "warm": "warm_",                 # a warm start (sweeps, flow-rate control)
}
SOLVER_OBJECTS = ("snes_", "ksp_", "pc_", "mat_", "fieldsplit_", "gmg_", "mg_", "sub_")
"""Option names of the solver objects of a run: the ones a prefixed run inherits."""


def dmda_coarsening_ok(sizes, levels: int) -> bool:
    """Whether PCMG can build ``levels`` levels from a DMDA of ``sizes`` by the DMDA's own
    coarsening (factor 2): its Q1 interpolation needs (n - 1) even on every finer level.

    >>> dmda_coarsening_ok((77, 161), 3), dmda_coarsening_ok((72, 140), 2)
    (True, False)
    """
    n = list(sizes)
    for _ in range(levels - 1):
        if any((k - 1) % 2 for k in n):
            return False
        n = [(k - 1) // 2 + 1 for k in n]
    return True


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
        if self.prefix:      # the unprefixed solver options apply to every run
            for key, value in self.opts.getAll().items():
                name = self.prefix + key
                if key.startswith(SOLVER_OBJECTS) and not self.opts.hasName(name):
                    self.opts.setValue(name, value)
                    self.inserted.append(name)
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
        raise SceneError(f"solver.preset: unknown preset {name!r} "
                         f"(known: {', '.join(PRESETS)})") from None


READ_AT_EXIT = ("options_", "malloc_", "objects_", "memory_view", "log_", "citations", "nox",
                "help", "on_error_", "check_pointer_intensity", "mpi_linear_solver_server")
"""Options PETSc reads only in PetscFinalize (or that are not a solver's): never reported by
:func:`unused` before it."""


def unused() -> list[str]:
    """The options in the database that nothing has read so far (``-name value``), from
    PETSc's own record (``PetscOptionsLeftGet``; petsc4py does not expose it). Call it after
    the solves, before PETSc finalizes; the options PETSc reads only then are left out."""
    import ctypes
    lib = ctypes.CDLL(PETSc.__file__)       # resolves through the module's libpetsc
    int_t = ctypes.c_int64 if PETSc.IntType().itemsize == 8 else ctypes.c_int32
    n = int_t(0)
    names, values = ctypes.POINTER(ctypes.c_char_p)(), ctypes.POINTER(ctypes.c_char_p)()
    lib.PetscOptionsLeftGet.argtypes = [ctypes.c_void_p, ctypes.POINTER(int_t),
                                        ctypes.POINTER(ctypes.POINTER(ctypes.c_char_p)),
                                        ctypes.POINTER(ctypes.POINTER(ctypes.c_char_p))]
    if lib.PetscOptionsLeftGet(None, ctypes.byref(n), ctypes.byref(names),
                               ctypes.byref(values)):
        return []
    out = []
    for k in range(n.value):
        name = names[k].decode()
        if not name.startswith(READ_AT_EXIT):
            value = values[k].decode() if values[k] else ""
            out.append(f"-{name}" + (f" {value}" if value else ""))
    lib.PetscOptionsLeftRestore.argtypes = lib.PetscOptionsLeftGet.argtypes
    lib.PetscOptionsLeftRestore(None, ctypes.byref(n), ctypes.byref(names),
                                ctypes.byref(values))
    return out

