"""Ctrl-C (SIGINT), and SIGTERM, that stop a run within one Newton iteration or time step.

PETSc calls back into Python for the residual, the Jacobian and the convergence test, and an
exception raised inside a callback is turned into a PETSc error code there, so Python's own
KeyboardInterrupt never reached the caller (a W = 142 solve ran on through Ctrl-C). Instead
:func:`install` makes SIGINT only set a flag; the solvers' convergence tests and TS monitors
stop the iteration when :func:`requested` (on any rank), and :func:`check`, called after each
``solve``, raises KeyboardInterrupt in ordinary Python, where it unwinds every retry and loop.
A second signal raises at once.

SIGTERM does the same: Open MPI's ``mpiexec`` answers Ctrl-C by sending SIGTERM to every rank
(and SIGKILL a few seconds later), and a batch system ends a job with it; without a handler the
ranks died at once without a word.
"""
from __future__ import annotations

import signal

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_state = {"requested": False, "installed": False, "signal": None}


def _handler(signum, frame):
    if _state["requested"]:                 # the second signal: no more waiting
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        raise KeyboardInterrupt
    _state["requested"] = True
    _state["signal"] = signum


def install() -> None:
    """Route SIGINT and SIGTERM to the flag (call once, after PETSc is initialised)."""
    for signum in SIGNALS:
        signal.signal(signum, _handler)
    _state["installed"] = True


def exit_status() -> int:
    """The exit status of a run stopped by the signal: 128 + its number (130 for SIGINT, 143
    for SIGTERM), as a shell reports a process killed by it."""
    return 128 + (_state["signal"] or signal.SIGINT)


def description() -> str:
    """What stopped the run, for its last message: "Ctrl-C" (SIGINT, also when nothing was
    received on this rank: another rank's signal stops it too) or SIGTERM (Open MPI's
    ``mpiexec`` passes Ctrl-C on as SIGTERM, about 2 s later)."""
    if _state["signal"] == signal.SIGTERM:
        return "SIGTERM: a batch system's, or mpiexec's on Ctrl-C"
    return "Ctrl-C"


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
