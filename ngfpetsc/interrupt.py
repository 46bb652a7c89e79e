"""Ctrl-C (SIGINT), and SIGTERM, that stop a run within one Newton iteration or time step.

PETSc calls back into Python for the residual, the Jacobian and the convergence test, and an
exception raised inside a callback is turned into a PETSc error code there, so Python's own
KeyboardInterrupt never reached the caller (a W = 142 solve ran on through Ctrl-C). Instead
:func:`install` makes SIGINT only set a flag; the solvers' convergence tests and TS monitors
stop the iteration when :func:`requested` (on any rank), and :func:`check`, called after each
``solve``, raises KeyboardInterrupt in ordinary Python, where it unwinds every retry and loop.
A second Ctrl-C raises at once.

SIGTERM sets the same flag: a batch system ends a job with it, and Open MPI's ``mpiexec``
answers Ctrl-C (which reaches the launcher alone: it puts the ranks in process groups of their
own) by sending the ranks SIGCONT at once, SIGTERM 1 s later and SIGKILL 1 s after that
(``odls_base_sigkill_timeout``, 1 s by default; measured). Without a handler the ranks died at
once without a word; now they stop at their next Newton step if it comes within that second,
and the first signal is announced either way (rank 0, on standard error, at its next Python
step: a residual, a Jacobian or a preconditioner application, which come many times within
a Newton step), so a run killed in a longer step still says why. A second SIGTERM does not
escalate: what follows it is the launcher's SIGKILL.
"""
from __future__ import annotations

import os
import signal

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_state = {"requested": False, "installed": False, "signal": None, "announce": False}


def _handler(signum, frame):
    if _state["requested"]:
        if signum == signal.SIGINT:             # the second Ctrl-C: no more waiting
            signal.signal(signal.SIGINT, signal.default_int_handler)
            raise KeyboardInterrupt
        return
    _state["requested"] = True
    _state["signal"] = signum
    if _state["announce"]:
        again = "; Ctrl-C again stops at once" if signum == signal.SIGINT else ""
        message = (f"ngfpetsc: {description()} received: stopping at the next Newton iteration "
                   f"or time step{again}\n")
        try:       # (not print: the handler may run while the main thread is inside a write
            os.write(2, message.encode())    # to the buffered stderr, or with a closed pipe)
        except OSError:
            pass


def install(announce: bool = False) -> None:
    """Route SIGINT and SIGTERM to the flag (call once, after PETSc is initialised);
    ``announce``: say so on standard error when the first one arrives (give it to rank 0
    only)."""
    for signum in SIGNALS:
        signal.signal(signum, _handler)
    _state["installed"] = True
    _state["announce"] = announce


def exit_status() -> int:
    """The exit status of a run stopped by the signal: 128 + its number (130 for SIGINT, 143
    for SIGTERM), as a shell reports a process killed by it."""
    return 128 + (_state["signal"] or signal.SIGINT)


def description() -> str:
    """What stopped the run, for its messages: "Ctrl-C" (SIGINT, also when nothing was
    received on this rank: another rank's signal stops it too) or SIGTERM (a batch system's,
    or Open MPI's ``mpiexec`` passing a Ctrl-C on, 1 s later)."""
    if _state["signal"] == signal.SIGTERM:
        return "SIGTERM, a batch system's or mpiexec's on Ctrl-C"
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


def run_script(main, written: str) -> None:
    """Run a script's ``main`` (the studies and figure scripts under runs/) with the handler
    installed, announcing on rank 0; when a signal stops it, end the process with
    :func:`exit_status` after one line on standard error naming the script, the signal and
    ``written``, what the script has left on disk."""
    import sys
    from pathlib import Path

    from mpi4py import MPI
    install(announce=MPI.COMM_WORLD.Get_rank() == 0)
    try:
        main()
    except KeyboardInterrupt:
        print(f"{Path(sys.argv[0]).stem}: interrupted ({description()}); {written}",
              file=sys.stderr)
        sys.exit(exit_status())
