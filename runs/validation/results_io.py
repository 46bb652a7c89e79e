"""What the validation studies share: writing their result files whole, and running them.

Each study writes ``runs/validation/results/<stem>.json`` and ``<stem>.md`` (atomically: a
crash never leaves a half-written file under the final name) and prints the markdown. Ctrl-C
stops a study at the next Newton step with exit status 130.
"""
from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "runs" / "validation" / "results"


def write_results(stem: str, data: dict, md: str, indent: int = 2) -> None:
    """``<stem>.json`` from ``data`` and ``<stem>.md`` from ``md``, both atomically."""
    from ngfpetsc.output import write_json_and_markdown
    write_json_and_markdown(OUT, stem, data, md, indent=indent)
    print(md)


def on_first_rank() -> bool:
    """Whether this process writes the results: rank 0 of the world under ``mpiexec`` (the
    studies whose independent solves go side by side, ``ngfpetsc.parallel.run_chains``)."""
    from petsc4py import PETSc
    return PETSc.COMM_WORLD.getRank() == 0


def run(main) -> None:
    """Run a study's ``main`` with the Ctrl-C (and SIGTERM) handler installed (exit 130, or
    143 for SIGTERM, when interrupted: ``ngfpetsc.interrupt.run_script``)."""
    from ngfpetsc import interrupt
    interrupt.run_script(main, "the result files written so far are complete")
