"""Collective reductions over all ranks of a communicator, in one place.

Each takes a PETSc communicator (``da.getComm()``, ``X.getComm()``) or an mpi4py one and a
local value, and returns the reduced value on every rank (mpi4py's ``allreduce``). Every rank
must call them in the same order.
"""
from __future__ import annotations


def _mpi(comm):
    return comm.tompi4py() if hasattr(comm, "tompi4py") else comm


def largest(comm, value):
    """The maximum of ``value`` over the ranks."""
    from mpi4py import MPI
    return _mpi(comm).allreduce(value, op=MPI.MAX)


def smallest(comm, value):
    """The minimum of ``value`` over the ranks."""
    from mpi4py import MPI
    return _mpi(comm).allreduce(value, op=MPI.MIN)


def total(comm, value):
    """The sum of ``value`` over the ranks."""
    from mpi4py import MPI
    return _mpi(comm).allreduce(value, op=MPI.SUM)


def on_all(comm, flag: bool) -> bool:
    """Whether ``flag`` holds on every rank."""
    from mpi4py import MPI
    return _mpi(comm).allreduce(flag, op=MPI.LAND)


def on_any(comm, flag: bool) -> bool:
    """Whether ``flag`` holds on at least one rank."""
    from mpi4py import MPI
    return _mpi(comm).allreduce(flag, op=MPI.LOR)
