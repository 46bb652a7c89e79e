"""Sweeps: one row per value, warm starts, atomic tables, restart without recomputation."""
import json

from conftest import run_cli

SWEEP = """\
[geometry]
W = 6.0
H = 8.0
spacing = 0.5

[control]
theta_deg = 26.0

[sweep]
key = "control.theta_deg"
values = {values}
"""


def run(tmp_path, values, out="sw"):
    p = tmp_path / "sweep.toml"
    p.write_text(SWEEP.format(values=values))
    r = run_cli(["run", str(p), "--out", str(tmp_path / out), "--no-plot"])
    assert r.returncode == 0, r.stderr
    return r, json.loads((tmp_path / out / "sweep.json").read_text())


def test_sweep_table_and_restart_skip_finished_points(tmp_path):
    r1, t1 = run(tmp_path, "[25.0, 26.0]")
    assert [row["value"] for row in t1["rows"]] == [25.0, 26.0]
    assert all(row["converged"] for row in t1["rows"])
    assert t1["rows"][0]["Q_star"] < t1["rows"][1]["Q_star"]          # steeper flows faster
    csv_lines = (tmp_path / "sw" / "sweep.csv").read_text().splitlines()
    assert csv_lines[0].startswith("value,converged") and len(csv_lines) == 3
    assert (tmp_path / "sw" / "points" / "001" / "summary.json").exists()
    # "restart" with one more value: the two finished points are reused, not recomputed
    r2, t2 = run(tmp_path, "[25.0, 26.0, 27.0]")
    assert r2.stdout.count("done before, skipped") == 2 and "(1 computed, 0 failed)" in r2.stdout
    assert t2["rows"][:2] == t1["rows"]
    assert t2["rows"][2]["value"] == 27.0 and t2["rows"][2]["converged"]


def test_a_corrupt_table_is_not_mistaken_for_results(tmp_path):
    (tmp_path / "sw").mkdir()
    (tmp_path / "sw" / "sweep.json").write_text('{"key": "control.theta_deg", "rows": [{"val')
    r, t = run(tmp_path, "[25.0]")
    assert "done before" not in r.stdout and len(t["rows"]) == 1


def test_bad_sweep_value_names_the_point(tmp_path):
    p = tmp_path / "sweep.toml"
    p.write_text(SWEEP.format(values="[25.0, 95.0]"))
    r = run_cli(["run", str(p), "--out", str(tmp_path / "o")])
    assert r.returncode == 2 and "sweep.values[1] = 95.0: control.theta_deg" in r.stderr
    assert not (tmp_path / "o").exists()


def test_a_changed_scene_recomputes_the_points_and_says_why(tmp_path):
    """Issue: re-running a finished sweep with other scene keys printed '0 computed' and kept
    the old rows (wrong answers, exit 0)."""
    r1, t1 = run(tmp_path, "[25.0, 26.0]")
    p = tmp_path / "sweep.toml"
    r2 = run_cli(["run", str(p), "--out", str(tmp_path / "sw"), "--no-plot",
                  "--set", "geometry.spacing=1", "--set", "effects.mu_w=0.5"])
    assert r2.returncode == 0, r2.stderr
    assert "done before" not in r2.stdout and "(2 computed, 0 failed)" in r2.stdout
    assert "geometry.spacing: 0.5 -> 1" in r2.stdout and "effects.mu_w: 0.32 -> 0.5" in r2.stdout
    t2 = json.loads((tmp_path / "sw" / "sweep.json").read_text())
    for old, new in zip(t1["rows"], t2["rows"]):
        assert new["Q_star"] != old["Q_star"]
        assert new["fingerprint"]["scene"]["effects"]["mu_w"] == 0.5
    s = json.loads((tmp_path / "sw" / "points" / "001" / "summary.json").read_text())
    assert s["scene"]["effects"]["mu_w"] == 0.5 and s["spacing"] == [1.0, 1.0]
    # an option that changes the answer counts too; a monitor does not
    r3 = run_cli(["run", str(p), "--out", str(tmp_path / "sw"), "--no-plot",
                  "--set", "geometry.spacing=1", "--set", "effects.mu_w=0.5", "-snes_monitor"])
    assert r3.stdout.count("done before, skipped") == 2
    r4 = run_cli(["run", str(p), "--out", str(tmp_path / "sw"), "--no-plot",
                  "--set", "geometry.spacing=1", "--set", "effects.mu_w=0.5",
                  "-ngf_pointwise_rtol", "1e-6"])
    assert "done before" not in r4.stdout and "ngf_pointwise_rtol" in r4.stdout


def test_a_shorter_sweep_leaves_no_points_of_the_longer_one(tmp_path):
    run(tmp_path, "[25.0, 26.0, 27.0]")
    _, t = run(tmp_path, "[25.0, 26.0]")
    assert len(t["rows"]) == 2
    assert sorted(d.name for d in (tmp_path / "sw" / "points").iterdir()) == ["000", "001"]


def test_a_no_flow_point_is_refused_before_any_solve(tmp_path):
    """Issue: a point at 40 deg crashed the sweep (NoFlowError traceback, exit 1) after the
    earlier points were solved."""
    p = tmp_path / "sweep.toml"
    p.write_text(SWEEP.format(values="[25.0, 40.0]"))
    r = run_cli(["run", str(p), "--out", str(tmp_path / "o")])
    assert r.returncode == 2, r.stderr
    assert "sweep.values[1] = 40.0: tan(theta) = 0.8391 >= mu_2" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "o").exists()


def test_points_computed_by_other_code_are_recomputed(tmp_path):
    """Issue: the fingerprint held only the version string (0.1.0 since the first commit), so
    a sweep resumed after a code change reused the old code's results. The record now holds
    the hash of the package's sources; a row made by other sources is recomputed."""
    from ngfpetsc import provenance
    r1, t1 = run(tmp_path, "[25.0, 26.0]")
    assert all(row["fingerprint"]["source_sha256"] == provenance.source_hash()
               for row in t1["rows"])
    path = tmp_path / "sw" / "sweep.json"
    for row in t1["rows"]:                      # as if an earlier version had written them
        row["fingerprint"]["source_sha256"] = "0" * 64
        (tmp_path / "sw" / "points" / f"{row['point']:03d}" / "row.json").write_text(
            json.dumps(row))
    path.write_text(json.dumps(t1))
    p = tmp_path / "sweep.toml"
    r2 = run_cli(["run", str(p), "--out", str(tmp_path / "sw"), "--no-plot"])
    assert r2.returncode == 0, r2.stderr
    assert "done before" not in r2.stdout and "(2 computed, 0 failed)" in r2.stdout
    assert "source_sha256" in r2.stdout
    summary = json.loads((tmp_path / "sw" / "points" / "000" / "summary.json").read_text())
    assert summary["code"]["source_sha256"] == provenance.source_hash()


def test_a_sweep_with_failed_points_exits_3_and_counts_them(tmp_path):
    """Issue: a sweep whose points all failed exited 0 with '2 points (2 computed)'."""
    p = tmp_path / "sweep.toml"
    p.write_text(SWEEP.format(values="[25.0, 26.0]"))
    r = run_cli(["run", str(p), "--out", str(tmp_path / "sw"), "--no-plot", "-ngf_max_it", "1",
                 "-ngf_continuation", "none"])
    assert r.returncode == 3, (r.returncode, r.stderr)
    assert "(2 computed, 2 failed)" in r.stdout
    assert "2 of 2 sweep points did not converge" in r.stderr
    rows = json.loads((tmp_path / "sw" / "sweep.json").read_text())["rows"]
    assert [row["converged"] for row in rows] == [False, False]


def test_a_directory_holds_one_kind_of_run(tmp_path):
    """Issue: a sweep written into a single run's directory left that run's summary.json,
    fields.h5 and flow.png beside sweep.csv, and a single run kept an earlier sweep's table
    and points/."""
    out = tmp_path / "sw"
    single = tmp_path / "single.toml"
    single.write_text(SWEEP.format(values="[25.0]").split("[sweep]")[0])
    assert run_cli(["run", str(single), "--out", str(out)]).returncode == 0
    assert (out / "summary.json").exists() and (out / "flow.png").exists()
    run(tmp_path, "[25.0, 26.0]")                   # a sweep into the same directory
    assert sorted(p.name for p in out.iterdir()) == ["points", "sweep.csv", "sweep.json"]
    assert run_cli(["run", str(single), "--out", str(out), "--no-plot"]).returncode == 0
    assert not any((out / name).exists() for name in ("points", "sweep.csv", "sweep.json"))
    assert (out / "summary.json").exists()


def test_the_sweep_header_names_the_swept_values_and_each_point_its_result(tmp_path):
    """Issue: the header showed the base scene's angle, and finished points printed nothing."""
    r, t = run(tmp_path, "[25.0, 26.0]")
    assert "sweep control.theta_deg = 25, 26" in r.stdout and "theta = 26 deg," in r.stdout
    for row in t["rows"]:
        assert f"Q* = {row['Q_star']:.6g}" in r.stdout


def _table(tmp_path, out, ranks=None, per_point=None):
    p = tmp_path / "sweep4.toml"
    p.write_text(SWEEP.format(values="[25.5, 26.0, 27.0, 28.0]"))
    extra = ["--set", f"sweep.ranks_per_point={per_point}"] if per_point else []
    r = run_cli(["run", str(p), "--out", str(tmp_path / out), "--no-plot", *extra], ranks=ranks)
    assert r.returncode == 0, r.stderr
    return r, json.loads((tmp_path / out / "sweep.json").read_text())["rows"]


def test_a_sweep_spread_over_mpi_groups_gives_the_serial_table(tmp_path):
    """Issue: sweeps ran every point on all ranks. With sweep.ranks_per_point = 1, N ranks
    run N points at a time, each group its block of the values in order; the first point of
    each block starts cold instead of warm, so the table equals the serial one to the solve's
    tolerance (pointwise 1e-9: Q* to about 1e-9), far inside 1e-7."""
    _, serial = _table(tmp_path, "serial")
    for ranks in (2, 3):
        r, rows = _table(tmp_path, f"n{ranks}", ranks=ranks, per_point=1)
        assert f"[group {ranks}/{ranks}]" in r.stdout
        assert [row["value"] for row in rows] == [row["value"] for row in serial]
        for a, b in zip(serial, rows):
            assert b["converged"]
            for key in ("Q_star", "v_max", "h_flow"):
                assert abs(b[key] / a[key] - 1) < 1e-7, (ranks, a["value"], key)
    # a rerun on one rank reuses the points the groups computed
    r, rows = _table(tmp_path, "n3")
    assert r.stdout.count("done before, skipped") == 4


def test_ranks_per_point_must_divide_the_ranks(tmp_path):
    p = tmp_path / "sweep4.toml"
    p.write_text(SWEEP.format(values="[25.5, 26.0, 27.0]"))
    r = run_cli(["run", str(p), "--out", str(tmp_path / "o"), "--no-plot",
                 "--set", "sweep.ranks_per_point=2"], ranks=3)
    assert r.returncode == 2
    assert "sweep.ranks_per_point = 2 does not divide the 3 MPI ranks" in r.stderr


def test_ctrl_c_in_a_grouped_sweep_keeps_the_finished_points(tmp_path):
    """Ctrl-C under mpiexec ends the job: Open MPI sends the ranks SIGTERM, the group still
    solving stops at its next Newton step, the group that had finished (waiting for the other)
    learns of it, and rank 0 says so (before, it waited until the launcher's SIGKILL, without
    a message). What a group finished stays: its point directory and row, and the table."""
    import shutil
    import signal
    import subprocess
    import sys
    import time

    import pytest

    from conftest import ROOT, cli_env
    if shutil.which("mpiexec") is None:
        pytest.skip("mpiexec not available")
    scene = tmp_path / "sweep.toml"
    # group 1 solves a 20 d layer (about a second), group 2 a 300 d one (57 Newton steps,
    # about 5 s): Open MPI's SIGTERM, 1 s after the Ctrl-C, comes while group 2 solves
    scene.write_text((ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml").read_text()
                     .replace("[output]", "[sweep]\nkey = \"geometry.H\"\nvalues = [20.0, 300.0]\n"
                              "ranks_per_point = 1\n\n[output]"))
    out = tmp_path / "sw"
    p = subprocess.Popen(["mpiexec", "-n", "2", sys.executable, "-m", "ngfpetsc", "run",
                          str(scene), "--out", str(out), "--set", "geometry.spacing=1",
                          "--no-plot"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, env=cli_env(), cwd=ROOT)
    deadline = time.monotonic() + 300
    for line in p.stdout:
        if "[group 1/2] sweep point 1/2: theta" in line or time.monotonic() > deadline:
            break
    p.send_signal(signal.SIGINT)
    rest, _ = p.communicate(timeout=120)
    assert p.returncode != 0
    assert "ngfpetsc: error: interrupted (" in rest and "Traceback" not in rest, rest
    table = json.loads((out / "sweep.json").read_text())
    assert table["rows"][0]["value"] == 20.0 and table["rows"][0]["converged"]
    for row in table["rows"]:               # (the 300 d point too, had it finished first)
        assert (out / "points" / f"{row['point']:03d}" / "row.json").exists()
    # a rerun computes only what is missing
    r = run_cli(["run", str(scene), "--out", str(out), "--set", "geometry.spacing=1",
                 "--no-plot"])
    assert r.returncode == 0 and "1/2: geometry.H = 20.0: done before, skipped" in r.stdout


def test_an_error_in_one_group_of_a_sweep_ends_every_rank_instead_of_a_hang(tmp_path):
    """A group whose point raises (here its point directory cannot be made: a file is in its
    place) used to leave the other group waiting at the end for ever (the code before was
    still waiting when killed after 30 s). Every rank now stops with the group's error."""
    import subprocess

    from conftest import ROOT
    scene = tmp_path / "sweep.toml"
    scene.write_text((ROOT / "runs" / "paper" / "fig3_w142_theta23.7.toml").read_text()
                     .replace("[output]", "[sweep]\nkey = \"geometry.H\"\nvalues = [20.0, 40.0]\n"
                              "ranks_per_point = 1\n\n[output]"))
    out = tmp_path / "sw"
    (out / "points").mkdir(parents=True)
    (out / "points" / "001").write_text("not a directory")
    try:
        r = run_cli(["run", str(scene), "--out", str(out), "--set", "geometry.spacing=1",
                     "--no-plot"], ranks=2, timeout=120)
    except subprocess.TimeoutExpired:
        raise AssertionError("the sweep hung after one group's error") from None
    assert r.returncode != 0
    assert "RuntimeError: sweep: group 2/2: FileExistsError" in r.stdout + r.stderr, r.stderr
    table = json.loads((out / "sweep.json").read_text())   # group 1's point is in the table
    assert table["rows"][0]["value"] == 20.0 and table["rows"][0]["converged"]


def test_a_flow_rate_sweep_row_counts_the_whole_search(tmp_path):
    """Issue: a control.Q_star sweep's row gave the last solve's Newton steps and time, not
    the search's."""
    p = tmp_path / "q.toml"
    p.write_text(SWEEP.replace("theta_deg = 26.0", "Q_star = 0.3").replace(
        'key = "control.theta_deg"', 'key = "control.Q_star"').format(values="[0.3, 0.5]"))
    r = run_cli(["run", str(p), "--out", str(tmp_path / "o"), "--no-plot"])
    assert r.returncode == 0, r.stderr
    rows = json.loads((tmp_path / "o" / "sweep.json").read_text())["rows"]
    for row in rows:
        s = json.loads((tmp_path / "o" / "points" / f"{row['point']:03d}" / "summary.json")
                       .read_text())
        assert row["snes_its"] == s["control"]["snes_its_total"]
        assert row["snes_its"] > s["solver"]["snes_its_total"]      # more than its last solve
