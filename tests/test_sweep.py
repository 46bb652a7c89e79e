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
    assert r2.stdout.count("done before, skipped") == 2 and "(1 computed)" in r2.stdout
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
