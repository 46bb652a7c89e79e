"""The shared runner of the studies under runs/ (``ngfpetsc.studies.run_cli``)."""
import json

import pytest

from ngfpetsc.studies import run_cli

SCENE = "runs/paper/fig2_theta28.0.toml"


def test_a_failed_run_is_never_read_as_an_earlier_runs_summary(tmp_path):
    """Issue: three of the four copies of this runner read out/summary.json without clearing
    the directory, so a run that crashed before writing reported the previous run's numbers."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "summary.json").write_text(json.dumps({"Q_star": 11.5, "solver": {}}))
    r = run_cli(["run", SCENE, "--set", "geometry.W=-1"], out, timeout=120)
    assert r.exit == 2 and not r.ok
    assert r.summary is None
    assert "geometry.W" in r.last_error


def test_a_run_returns_its_own_summary(tmp_path):
    r = run_cli(["run", SCENE, "--no-plot", "-ngf_quiet", "--set", "geometry.spacing=1",
                 "--set", "geometry.H=10"], tmp_path / "o", timeout=300)
    assert r.ok, r.stderr
    assert r.summary["solver"]["converged"]
    assert r.summary["scene"]["geometry"]["H"] == 10


def test_solve_and_collect_reports_what_the_outputs_report_and_names_a_failure():
    """The studies' one copy of "solve, check, collect" (issue 26 item 6; ten scripts had
    their own): the scalars are summary.json's, a failure names the scene, its grid and the
    reason, and a study that records failures gets the solution without outputs."""
    import pytest
    from conftest import scene
    from ngfpetsc.output import collect
    from ngfpetsc.studies import solve_and_collect
    sc = scene(W=4.0, H=5.0, spacing=0.5)
    r = solve_and_collect(sc)
    assert r.solution.converged and r.seconds > 0
    assert r.scalars == collect(r.solution)["scalars"]
    bad = scene(W=4.0, H=5.0, spacing=0.5, solver={"max_it": 1, "continuation": "none"})
    with pytest.raises(RuntimeError, match=r"spacing 0.5 x 0.5 d, theta = 28 deg\): DIVERGED"):
        solve_and_collect(bad)
    failed = solve_and_collect(bad, require=False)
    assert not failed.solution.converged and failed.data is None


def test_the_precheck_monitor_reports_each_steps_ln_g_change_to_the_runner(tmp_path):
    """``-ngf_precheck_monitor`` prints, for every Newton step, the largest decrease of ln g
    with its node and the largest increase (what runs/bench/cold_path.py counts), and the
    runner hands the study the standard output: one such line per step of every stage."""
    import re
    import numpy as np
    r = run_cli(["run", SCENE, "--no-plot", "--set", "geometry.spacing=1",
                 "--set", "geometry.H=10", "-ngf_precheck_monitor"], tmp_path / "o", timeout=300)
    assert r.ok, r.stderr
    pat = re.compile(r"ln g change (\S+) \(x = (\S+), z = (\S+)\) to (\S+)")
    found = [tuple(map(float, m.groups())) for m in pat.finditer(r.stdout)]
    steps = sum(level["snes_its"] for level in r.summary["solver"]["levels"])
    assert steps > 0 and len(found) == steps
    for low, x, z, high in found:      # the node of the decrease: one of the 1 d grid's
        assert x in np.arange(20.0) and z in np.arange(10.0) + 0.5, (x, z)


def test_the_capacity_probe_reports_a_failed_probe_as_unknown(monkeypatch):
    """``two_process_capacity`` times a probe alone and two at once; a probe process that fails
    gives None, not a ratio of the times of crashed processes (a review found the exit codes
    unchecked)."""
    from ngfpetsc import studies
    monkeypatch.setattr(studies, "CAPACITY_PROBE", "raise SystemExit(3)")
    assert studies.two_process_capacity() is None
    monkeypatch.setattr(studies, "CAPACITY_PROBE", "pass")
    capacity = studies.two_process_capacity()
    assert capacity is not None and capacity > 0.0


def _scripts_with_examples():
    from conftest import ROOT
    return sorted(p for p in (ROOT / "runs").glob("*/*.py")
                  if any(">>> " in ln and "+SKIP" not in ln for ln in p.read_text().splitlines()))


@pytest.mark.parametrize("path", _scripts_with_examples(),
                         ids=lambda p: f"{p.parent.name}/{p.name}")
def test_a_study_scripts_examples_hold(path):
    """The docstring examples of the scripts under runs/ (pytest collects the package's alone):
    each script loaded from its file (``conftest.load_script``) and its doctests run."""
    import doctest
    from conftest import load_script
    result = doctest.testmod(load_script(path))
    assert result.attempted > 0 and result.failed == 0, result
