"""Independent chains side by side over MPI (``ngfpetsc.parallel.run_chains``): what the
studies and the figure driver use where they sweep, the rule of ``sweep.ranks_per_point``."""
import json
import shutil
import subprocess
import sys

import pytest

from conftest import ROOT, cli_env
from ngfpetsc.parallel import blocks

SCRIPT = """
import json, sys
from petsc4py import PETSc
from ngfpetsc.parallel import run_chains
from ngfpetsc.scene import scene_from_dict
from ngfpetsc.solver import solve

def chain(angles, comm):
    if angles == "fail":
        raise ValueError("this chain fails")
    if angles == "fail on the second rank":       # e.g. a gathered field only on rank 0
        if comm.getRank() == 1:
            raise ValueError("this rank fails")
        return {"rank": comm.getRank()}
    if angles == "rank":
        return {"rank": comm.getRank()}
    out, X = [], None
    for th in angles:       # a warm-started theta sweep on this group's communicator
        sc = scene_from_dict({"geometry": {"W": 4.0, "H": 5.0, "spacing": 0.5},
                              "control": {"theta_deg": th}})
        sol = solve(sc, X0=X, verbose=False, comm=comm)
        X = sol.start_state
        out.append(sol.flow_rate())
    return {"Q": out, "comm_size": comm.getSize()}

chains, per, out = json.loads(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
rank = PETSc.COMM_WORLD.getRank()
try:
    got = run_chains(chains, chain, ranks_per_chain=per)
except RuntimeError as exc:
    open(f"{out}/error{rank}.txt", "w").write(str(exc))
    sys.exit(3)
open(f"{out}/result{rank}.json", "w").write(json.dumps(got))
"""

CHAINS = [[29.0, 28.0], [27.0], [28.5, 28.0, 27.5]]


def _run(tmp_path, chains, ranks, per):
    script = tmp_path / "chains.py"
    script.write_text(SCRIPT)
    out = tmp_path / f"out_{ranks}_{per}_{len(chains)}"
    out.mkdir()
    cmd = [sys.executable, str(script), json.dumps(chains), str(per), str(out)]
    if ranks > 1:
        if shutil.which("mpiexec") is None:
            pytest.skip("mpiexec not available")
        cmd = ["mpiexec", "-n", str(ranks)] + cmd
    r = subprocess.run(cmd, capture_output=True, text=True, env=cli_env(), cwd=ROOT,
                       timeout=300)
    return r, out


def _results(run):
    r, out = run
    assert r.returncode == 0, r.stdout + r.stderr
    return {int(p.stem[len("result"):]): json.loads(p.read_text())
            for p in out.glob("result*.json")}


def test_blocks_are_contiguous_ordered_and_balanced():
    for n in range(0, 12):
        for groups in range(1, 5):
            b = blocks(n, groups)
            assert len(b) == groups
            assert [k for blk in b for k in blk] == list(range(n))
            sizes = [len(blk) for blk in b]
            assert max(sizes) - min(sizes) <= 1


def test_chains_over_two_and_three_ranks_give_the_serial_results(tmp_path):
    serial = _results(_run(tmp_path, CHAINS, 1, 1))[0]
    assert [c["comm_size"] for c in serial] == [1, 1, 1]
    for ranks, per in ((2, 1), (3, 1), (2, 2)):
        got = _results(_run(tmp_path, CHAINS, ranks, per))
        assert sorted(got) == list(range(ranks))        # every rank has every chain's result
        for rank_result in got.values():
            assert [c["comm_size"] for c in rank_result] == [per] * len(CHAINS)
            for mine, ref in zip(rank_result, serial):
                assert mine["Q"] == pytest.approx(ref["Q"], rel=1e-7)


def test_a_failing_chain_fails_every_rank_with_its_message(tmp_path):
    r, out = _run(tmp_path, [[28.0], "fail", [27.0]], 2, 1)
    assert r.returncode == 3, r.stdout + r.stderr
    errors = [p.read_text() for p in sorted(out.glob("error*.txt"))]
    assert len(errors) == 2
    assert all("this chain fails" in e and "chain 1" in e for e in errors)


def test_the_result_of_a_chain_is_its_groups_first_rank(tmp_path):
    """Issue (review): with one group of two ranks every rank's result was sent and the last
    rank's kept; results follow the gather convention of rank 0 holding the fields."""
    got = _results(_run(tmp_path, ["rank", "rank"], 2, 2))
    assert all(r == [{"rank": 0}, {"rank": 0}] for r in got.values())


def test_a_chain_failing_on_one_rank_of_its_group_fails_the_whole_group(tmp_path):
    """Issue (review): the rank that raised left the group while the other went on to the
    next chain's collectives (a hang); now the group agrees after every chain."""
    r, out = _run(tmp_path, ["fail on the second rank", "rank"], 2, 2)
    assert r.returncode == 3, r.stdout + r.stderr
    errors = [p.read_text() for p in sorted(out.glob("error*.txt"))]
    assert len(errors) == 2
    assert any("this rank fails" in e for e in errors)
    assert all("chain 0" in e for e in errors)
