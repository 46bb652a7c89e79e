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


def blocks(n: int, groups: int) -> list[list[int]]:
    """The items 0 .. n-1 in ``groups`` contiguous blocks, in order, sizes differing by at
    most one: how a sweep's points (``sweep.ranks_per_point``) and a study's chains are shared
    among groups of ranks, so that every block is a chain of warm starts.

    >>> blocks(5, 2)
    [[0, 1, 2], [3, 4]]
    >>> blocks(2, 3)
    [[0], [1], []]
    """
    return [[k for k in range(n) if k * groups // n == g] for g in range(groups)]


def groups_of(world, ranks_per_group: int):
    """Split ``world`` (mpi4py) into groups of ``ranks_per_group`` consecutive ranks.

    Returns (sub, color, count): this rank's group communicator (mpi4py; None when there is a
    single group, which is ``world`` itself), its group number and the number of groups. The
    caller frees ``sub``. ``ranks_per_group`` must divide the world's size."""
    size = world.Get_size()
    if ranks_per_group < 1 or size % ranks_per_group:
        raise ValueError(f"{ranks_per_group} ranks per group do not divide {size} ranks")
    count = size // ranks_per_group
    color = world.Get_rank() // ranks_per_group
    sub = world.Split(color, world.Get_rank()) if count > 1 else None
    return sub, color, count


def run_chains(chains: list, solve_chain, ranks_per_chain: int = 1) -> list:
    """Solve independent chains of items side by side over PETSc's world.

    ``chains`` is a list of work items (e.g. one theta sweep each); ``solve_chain(item, comm)``
    solves one on the PETSc communicator ``comm`` (its own warm starts inside) and returns a
    picklable result, the one of the group's first rank (the rank that holds gathered fields).
    The world's ranks form groups of ``ranks_per_chain`` (:func:`groups_of`); group g solves
    the chains of block g (:func:`blocks`), in order. Returns every chain's result, in the order
    of ``chains``, on every rank. After each chain the ranks of a group agree whether any of
    them failed or was interrupted, and stop together: a chain that raises fails every rank
    (a RuntimeError naming it; on a single rank the exception itself), Ctrl-C on any rank is a
    KeyboardInterrupt on every rank, never a hang."""
    from mpi4py import MPI
    from petsc4py import PETSc
    world = PETSc.COMM_WORLD.tompi4py()
    sub, color, count = groups_of(world, ranks_per_chain)
    group = sub if sub is not None else world
    comm = PETSc.Comm(sub) if sub is not None else PETSc.COMM_WORLD
    mine, error, raised, interrupted = {}, None, None, False
    try:
        for k in blocks(len(chains), count)[color]:
            result = None
            try:
                result = solve_chain(chains[k], comm)
            except KeyboardInterrupt:
                interrupted = True
            except Exception as exc:
                raised = exc
                error = f"chain {k} (group {color + 1}/{count}): {type(exc).__name__}: {exc}"
            if group.allreduce(interrupted or error is not None, op=MPI.LOR):
                if not interrupted and error is None:
                    error = f"chain {k} (group {color + 1}/{count}): failed on another rank"
                break
            mine[k] = result
        lead = group.Get_rank() == 0
        gathered = world.allgather((mine if lead else {}, error, interrupted))
    finally:
        if sub is not None:
            sub.Free()
    if any(stop for _, _, stop in gathered):
        raise KeyboardInterrupt
    if raised is not None and world.Get_size() == 1:
        raise raised
    errors = list(dict.fromkeys(e for _, e, _ in gathered if e))
    if errors:
        raise RuntimeError("; ".join(errors))
    results = {k: r for m, _, _ in gathered for k, r in m.items()}
    return [results[k] for k in range(len(chains))]
