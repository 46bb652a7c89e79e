"""Ctrl-C (SIGINT) that stops a run within one Newton iteration or time step.

PETSc calls back into Python for the residual, the Jacobian and the convergence test, and an
exception raised inside a callback is turned into a PETSc error code there, so Python's own
KeyboardInterrupt never reached the caller (a W = 142 solve ran on through Ctrl-C). Instead
:func:`install` makes SIGINT only set a flag; the solvers' convergence tests and TS monitors
stop the iteration when :func:`requested` (on any rank), and :func:`check`, called after each
``solve``, raises KeyboardInterrupt in ordinary Python, where it unwinds every retry and loop.
A second Ctrl-C raises at once.
"""
from __future__ import annotations

import signal

_state = {"requested": False, "installed": False}


def _handler(signum, frame):
    if _state["requested"]:                 # the second Ctrl-C: no more waiting
        signal.signal(signal.SIGINT, signal.default_int_handler)
        raise KeyboardInterrupt
    _state["requested"] = True


def install() -> None:
    """Route SIGINT to the flag (call once, after PETSc is initialised)."""
    signal.signal(signal.SIGINT, _handler)
    _state["installed"] = True


def requested(comm=None) -> bool:
    """Whether Ctrl-C was pressed, on this rank or (with ``comm``, collective) on any rank."""
    flag = _state["requested"]
    if comm is not None and comm.getSize() > 1:
        from .parallel import on_any
        flag = on_any(comm, flag)
    return flag


def check(comm=None) -> None:
    """Raise KeyboardInterrupt if Ctrl-C was pressed (collective with ``comm``)."""
    if requested(comm):
        raise KeyboardInterrupt
