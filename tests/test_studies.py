"""The shared runner of the studies under runs/ (``ngfpetsc.studies.run_cli``)."""
import json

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
