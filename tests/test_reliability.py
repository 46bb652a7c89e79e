"""Everyday-use guards: Ctrl-C, the pre-flight size check."""
import re
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, cli_env, run_cli

WIDE = ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml"


MARKER_DEADLINE = 300.0    # s: a run that has not shown its marker by then is hung


def start_until(scene, out, marker: str, ranks: int | None = None,
                spacing: float = 1.0) -> subprocess.Popen:
    """Start ``ngfpetsc run scene`` at ``spacing`` (under ``mpiexec -n ranks`` if given) and
    return once its output shows ``marker`` (the run is killed and the test fails if it does
    not within ``MARKER_DEADLINE``).

    The lines are read by a thread into a queue: ``select`` on the pipe with a buffered
    ``readline`` (the earlier version) misses lines already in the reader's buffer, so the
    marker was seen only when more output came, at the end of the run, and the signal that
    should have stopped a sweep's second point arrived after the sweep had finished (the
    intermittent exit 0 of the Ctrl-C sweep test). :func:`finish` waits for the run."""
    import queue
    import threading
    launcher = []
    if ranks is not None:
        import shutil
        if shutil.which("mpiexec") is None:
            pytest.skip("mpiexec not available")
        launcher = ["mpiexec", "-n", str(ranks)]
    p = subprocess.Popen(launcher + [sys.executable, "-m", "ngfpetsc", "run", str(scene),
                                     "--out", str(out), "--set", f"geometry.spacing={spacing}",
                                     "--no-plot"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=cli_env(), cwd=ROOT)
    p.lines, arrived = [], queue.Queue()

    def read():
        for line in p.stdout:
            p.lines.append(line)
            arrived.put(line)
        arrived.put(None)

    p.reader = threading.Thread(target=read, daemon=True)
    p.reader.start()
    deadline = time.monotonic() + MARKER_DEADLINE
    p.marker_line = 0
    while True:
        try:
            line = arrived.get(timeout=max(0.0, deadline - time.monotonic()))
        except queue.Empty:
            p.kill()
            p.wait()
            raise AssertionError(f"no {marker!r} in the output within {MARKER_DEADLINE} s")
        if line is None:
            raise AssertionError(f"the run ended without printing {marker!r}")
        p.marker_line += 1                   # the lines read so far, the marker included
        if marker in line:
            return p


def finish(p: subprocess.Popen, timeout: float = 120) -> tuple[str, str]:
    """Wait for a run started by :func:`start_until`: (its stdout after the marker, stderr)."""
    err = p.stderr.read()
    p.wait(timeout=timeout)
    p.reader.join(timeout=10)
    return "".join(p.lines[p.marker_line:]), err


@pytest.mark.parametrize("signum, status, name", [(signal.SIGINT, 130, "Ctrl-C"),
                                                   (signal.SIGTERM, 143, "SIGTERM")],
                         ids=["ctrl_c", "sigterm"])
def test_ctrl_c_or_sigterm_stops_a_solve_quickly_and_writes_nothing(tmp_path, signum, status,
                                                                    name):
    """Issue: SIGINT to a running W = 142 solve was ignored through many Newton steps; SIGTERM
    (a batch system's end of a job, Open MPI's mpiexec's on Ctrl-C) killed it without a word.

    Asserted by what the run does after the signal, not by a wall-clock time: it ends with
    exit 130 (143 for SIGTERM, as a shell reports a process killed by it) within a few Newton
    lines (the interrupt is checked at every Newton step; lines already in the pipe's buffer
    may still arrive), long before the rest of the solve, and says why."""
    out = tmp_path / "o"
    p = start_until(WIDE, out, "newton   3")       # Newton is running
    p.send_signal(signum)
    rest, err = finish(p)
    assert p.returncode == status, err
    after = sum(1 for line in rest.splitlines() if re.search(r"newton +\d+ ", line))
    assert after <= 5, rest
    assert f"interrupted ({name}" in err and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


def test_ctrl_c_to_mpiexec_is_announced_and_writes_nothing(tmp_path):
    """Ctrl-C to ``mpiexec -n 2`` reaches the launcher alone (Open MPI puts the ranks in
    process groups of their own); 1 s later it sends the ranks SIGTERM and 1 s after
    that SIGKILL (``odls_base_sigkill_timeout``). Rank 0 says why the run stops (before the
    SIGTERM handler the ranks died without a word, exit 1), nothing is written, and no
    traceback. (Whether the stop's own last line comes before the SIGKILL depends on the
    length of a Newton step against Open MPI's second, so it is not asserted: docs/usage.md,
    exit status 143.)"""
    out = tmp_path / "o"
    p = start_until(WIDE, out, "newton   3", ranks=2, spacing=0.25)
    p.send_signal(signal.SIGINT)
    rest, err = finish(p)
    assert p.returncode != 0, err
    assert "SIGTERM, a batch system's or mpiexec's on Ctrl-C received: stopping" in err, err
    assert "Traceback" not in err, err
    assert not out.exists() or not any(out.iterdir())


@pytest.fixture
def fresh_interrupt(monkeypatch):
    """``ngfpetsc.interrupt`` as before any signal, its handlers put back afterwards."""
    from ngfpetsc import interrupt
    monkeypatch.setattr(interrupt, "_state", {"requested": False, "installed": False,
                                              "signal": None, "announce": False})
    handlers = {s: signal.getsignal(s) for s in interrupt.SIGNALS}
    yield interrupt
    for s, h in handlers.items():
        signal.signal(s, h)


def test_the_first_signal_is_announced_and_only_a_second_ctrl_c_escalates(fresh_interrupt,
                                                                        capfd):
    """The handler itself: the first signal sets the flag and is announced once (where asked);
    a second SIGTERM does not escalate (a launcher's SIGKILL follows it anyway), a second
    Ctrl-C raises at once."""
    interrupt = fresh_interrupt
    interrupt._state["announce"] = True
    interrupt._handler(signal.SIGTERM, None)
    assert interrupt.requested() and interrupt.exit_status() == 143
    interrupt._handler(signal.SIGTERM, None)
    err = capfd.readouterr().err
    assert err.count("received: stopping at the next Newton iteration") == 1, err
    assert "SIGTERM" in err and "again" not in err
    with pytest.raises(KeyboardInterrupt):
        interrupt._handler(signal.SIGINT, None)


def test_a_ctrl_c_is_announced_on_the_announcing_rank_only(fresh_interrupt, capfd):
    interrupt = fresh_interrupt
    interrupt._handler(signal.SIGINT, None)                 # announce=False: another rank
    assert interrupt.requested() and interrupt.exit_status() == 130
    assert capfd.readouterr().err == ""
    interrupt._state.update(requested=False, announce=True)
    interrupt._handler(signal.SIGINT, None)
    assert "Ctrl-C received: stopping" in capfd.readouterr().err


def test_a_script_stopped_by_a_signal_exits_with_its_status_and_says_what_it_left(
        fresh_interrupt, capfd, monkeypatch):
    """``interrupt.run_script``, the runs/ scripts' one wrapper (figures.py, local_eps.py, the
    validation studies): SIGTERM during ``main`` -> exit 143 and one line naming the script,
    the signal and what is on disk."""
    interrupt = fresh_interrupt
    monkeypatch.setattr("sys.argv", ["runs/paper/some_study.py"])

    def main():
        interrupt._handler(signal.SIGTERM, None)
        interrupt.check()

    with pytest.raises(SystemExit) as stop:
        interrupt.run_script(main, "nothing written")
    assert stop.value.code == 143
    err = capfd.readouterr().err
    assert "some_study: interrupted (SIGTERM" in err and err.endswith("nothing written\n"), err


def test_a_signal_after_the_last_solve_still_ends_the_run_as_interrupted(tmp_path, monkeypatch,
                                                                          fresh_interrupt,
                                                                          capsys):
    """A signal that comes after the last Newton step's check (while the results are written)
    ended the run with exit 0 after its announcement; it ends with the signal's status and
    says the files are complete."""
    from conftest import SMALL_SCENE
    from ngfpetsc import cli
    interrupt = fresh_interrupt

    def finished_then_signalled(*args):
        interrupt._handler(signal.SIGTERM, None)
        return 0
    monkeypatch.setattr(cli, "_run", finished_then_signalled)
    scene = tmp_path / "small.toml"
    scene.write_text(SMALL_SCENE)
    status = cli.main(["run", str(scene), "--out", str(tmp_path / "o"), "--no-plot"])
    assert status == 143
    assert "after the last solve: every file of this run is written" in capsys.readouterr().err


def test_a_run_that_cannot_fit_is_refused_before_anything_is_built(tmp_path):
    """Issue: W = H = 1000 at 0.01 d (1e10 unknowns) started Newton on a 2M-unknown level."""
    scene = tmp_path / "huge.toml"
    scene.write_text("[geometry]\nW = 1000.0\nH = 1000.0\nspacing = 0.01\n\n"
                     "[control]\ntheta_deg = 25.0\n")
    t0 = time.perf_counter()
    r = run_cli(["run", str(scene), "--out", str(tmp_path / "o")])
    assert r.returncode == 2, r.stderr
    assert time.perf_counter() - t0 < 20
    assert "geometry: 1e+10 unknowns need about" in r.stderr and "this machine has" in r.stderr
    assert "-ngf_skip_size_check" in r.stderr
    assert not (tmp_path / "o").exists()


def test_a_failed_mumps_factorisation_is_reported_as_what_it_is():
    """Issue: a MUMPS failure (INFOG(1) = -8 on 3 ranks) was reported as a grid problem."""
    import numpy as np
    from petsc4py import PETSc
    from ngfpetsc.newton import factor_code
    from ngfpetsc.solution import MUMPS_MEANING
    A = PETSc.Mat().createAIJ([4, 4], nnz=1, comm=PETSc.COMM_SELF)
    for i in range(3):                        # row 3 empty: structurally singular
        A.setValue(i, i, 1.0 + i)
    A.setValue(3, 3, 0.0)
    A.assemble()
    ksp = PETSc.KSP().create(comm=PETSc.COMM_SELF)
    ksp.setOperators(A)
    ksp.setType("preonly")
    pc = ksp.getPC()
    pc.setType("lu")
    pc.setFactorSolverType("mumps")
    b, x = A.createVecs()
    b.set(1.0)
    ksp.solve(b, x)
    assert ksp.getConvergedReason() < 0
    code = factor_code(pc)
    assert code == -10 and "singular" in MUMPS_MEANING[code]
    assert not np.all(np.isfinite(x.getArray())) or ksp.getConvergedReason() < 0


def test_ctrl_c_in_a_sweep_keeps_the_finished_points(tmp_path):
    scene = tmp_path / "sweep.toml"
    # a geometry key: the second point is a cold solve (no warm start) of the 0.25 d grid,
    # its 1, 0.5 and 0.25 d levels (20 s and more; the 140 d, 1 d point before it: 1 to 3 s),
    # so the signal sent as soon as it starts lands inside it on a loaded machine too (with a
    # 0.5 d second point, 4 s, a loaded full-suite run twice saw exit 0, the sweep complete:
    # not reproduced alone or beside other solves)
    scene.write_text(WIDE.read_text().replace("[output]", "[sweep]\nkey = \"geometry.spacing\"\n"
                                               "values = [1.0, 0.25]\n\n[output]"))
    out = tmp_path / "sw"
    p = start_until(scene, out, "sweep point 2/2: geometry.spacing")   # the second started
    p.send_signal(signal.SIGINT)
    rest, err = finish(p)
    assert p.returncode == 130, (err, rest)
    import json
    table = json.loads((out / "sweep.json").read_text())
    assert [r["value"] for r in table["rows"]] == [1.0] and table["rows"][0]["converged"]
    assert (out / "points" / "000" / "summary.json").exists()
    assert not (out / "points" / "001").exists()


def _no_slip_run(tmp_path, spacing, theta=26, extra=()):
    from conftest import ROOT, run_cli
    out = tmp_path / "ns"
    r = run_cli(["run", str(ROOT / "runs" / "paper" / "fig2_theta28.0.toml"), "--out", str(out),
                 "--set", "effects.walls=no_slip", "--set", "effects.mu_w=",
                 "--set", f"geometry.spacing={spacing}", "--set", f"control.theta_deg={theta}",
                 "--no-plot", *extra])
    # every run is warned that no-slip walls have no grid-converged answer (wall_laws)
    assert "warning: no-slip walls meet the free surface in a singular corner" in r.stderr
    return r, out


def test_no_slip_walls_at_a_quarter_d_converge_cold_to_the_warm_started_solution(tmp_path):
    """No-slip walls, W = 19, 26 deg, 0.25 d: the cold solve failed (DIVERGED_FNORM_NAN, then
    DIVERGED_DTOL at its 0.25 d stage) while a warm start from the 24 deg solution converged to
    Q* = 4.696296 (runs/validation/results/no_slip_grid.md). With the refined stages' ln g
    extrapolated to the free surface (``sequencing.prolong``) the cold solve reaches the same
    solution: both solve the same discrete equations to pointwise 1e-9."""
    import json

    r, out = _no_slip_run(tmp_path, 0.25)
    assert r.returncode == 0, r.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["solver"]["converged"]
    assert abs(summary["Q_star"] / 4.696296 - 1) < 1e-6


def test_a_diverging_pseudo_transient_phase_ends_finite_not_in_nan(tmp_path):
    """No-slip walls at 0.125 d, 24 deg (a known failure, docs/robustness.md; the case was
    0.25 d, 26 deg until the refined stages' start changed): a PTC phase left the physical
    domain, |F| grew from 0.6 to 1e19 and the next residual overflowed, so the solve ended in
    DIVERGED_FNORM_NAN. Now a step is halved until its residual is finite and a phase whose
    |F| grows 1e8-fold ends as DIVERGED_DTOL: still exit 3, but from a finite state, and the
    reason says divergence, not NaN. No phase ends in NaN either: the merit search of a
    Newton phase whose every trial point overflowed took its first trial step anyway
    (DIVERGED_FNORM_NAN in the 0.125 d stage at 26 deg), and now takes none. The 24 deg case
    reaches its diverging PTC phase with the Newton phases' steps in (ell, ln g)
    (``-ngf_fluidity_step log``); with the default linear fluidity step it fails in other
    phases, none of them in NaN either."""
    import json

    r, out = _no_slip_run(tmp_path, 0.125, theta=24)
    assert r.returncode == 3, r.stderr
    solver = json.loads((out / "summary.json").read_text())["solver"]
    reasons = [p["reason"] for level in solver["levels"] for p in level["phases"]]
    assert not solver["converged"] and not any("NAN" in x for x in reasons), reasons
    r, out = _no_slip_run(tmp_path, 0.125, theta=24, extra=("-ngf_fluidity_step", "log"))
    assert r.returncode == 3, r.stderr
    assert "FNORM_NAN" not in r.stderr and "did not converge" in r.stderr
    solver = json.loads((out / "summary.json").read_text())["solver"]
    assert not solver["converged"] and "FNORM_NAN" not in solver["reason"]
    reasons = [p["reason"] for level in solver["levels"] for p in level["phases"]]
    assert "DIVERGED_DTOL" in reasons and not any("NAN" in x for x in reasons)
    r, out = _no_slip_run(tmp_path, 0.125, theta=26)
    assert r.returncode == 3, r.stderr
    solver = json.loads((out / "summary.json").read_text())["solver"]
    reasons = [p["reason"] for level in solver["levels"] for p in level["phases"]]
    assert not any("NAN" in x for x in reasons), reasons


def test_a_failed_direct_second_order_attempt_gives_way_to_the_nodal_route():
    """mu_w = 1 (W = 19, 0.25 d): the second-order equations straight from the interpolated
    0.5 d solution fail their Newton phase. The attempt is given up after that phase alone
    (with the whole fallback chain it converged only in its last PTC, 186 Newton steps in
    all), and the stage is solved the nodal way from the same start, then the second-order
    stage: the same solution as -ngf_second_order_start nodal."""
    from conftest import ROOT, petsc_options

    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import solve
    sc = load_scene(ROOT / "runs" / "paper" / "fig2_theta28.0.toml",
                    ["effects.mu_w=1.0", "geometry.spacing=0.25"])
    direct = solve(sc, verbose=False)
    assert direct.converged, direct.reason
    given_up = [lv for lv in direct.levels if lv.get("abandoned")]
    assert len(given_up) == 1 and "stress_ratio" in given_up[0]
    assert [p["phase"] for p in given_up[0]["phases"]] == ["newton"]
    last = direct.levels[-2:]
    assert "stress_ratio" not in last[0] and "stress_ratio" in last[1]
    with petsc_options({"ngf_second_order_start": "nodal"}):
        nodal = solve(sc, verbose=False)
    assert nodal.converged and not any(lv.get("abandoned") for lv in nodal.levels)
    assert abs(direct.flow_rate() / nodal.flow_rate() - 1) < 1e-8
