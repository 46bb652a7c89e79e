"""Flow-rate control: the angle is found so that Q* hits its target to relative 1e-4."""
import math
import re

import pytest

from conftest import run_cli, scene, solved
from ngfpetsc.column import NoFlowError
from ngfpetsc.flow_control import solve_flow_rate
from ngfpetsc.scene import SceneError, scene_from_dict


def test_target_flow_rate_is_hit_and_consistent_with_angle_control():
    sc = scene_from_dict({"geometry": {"W": 6.0, "H": 8.0, "spacing": 0.5},
                          "control": {"Q_star": 0.4}})
    sol = solve_flow_rate(sc, verbose=False)
    assert sol.converged
    q = sol.flow_rate()
    assert abs(q / 0.4 - 1) < 1e-4
    theta = sol.control["theta_deg"]
    assert sol.scene.theta_deg == theta and sol.control["iterations"] >= 3
    # an independent angle-controlled solve at the angle found gives the same flow rate
    again, _ = solved(scene(W=6.0, H=8.0, spacing=0.5, theta=theta))
    assert math.isclose(again.flow_rate(), q, rel_tol=1e-7)


def test_unreachable_target_stops_with_a_reason():
    sc = scene_from_dict({"geometry": {"W": 6.0, "H": 8.0, "spacing": 0.5},
                          "control": {"Q_star": 1e4}})
    with pytest.raises(NoFlowError, match="control.Q_star: no steady flow carries"):
        solve_flow_rate(sc, verbose=False)


@pytest.mark.parametrize("control", [{}, {"theta_deg": 28.0, "Q_star": 1.0}])
def test_exactly_one_control(control):
    with pytest.raises(SceneError, match="control.theta_deg: give exactly one"):
        scene_from_dict({"geometry": {"W": 6.0, "H": 8.0, "spacing": 0.5}, "control": control})


def test_flow_rate_control_from_the_command_line(small_scene, tmp_path):
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "o"), "--no-plot",
                 "--set", "control.theta_deg=", "--set", "control.Q_star=0.3",
                 "--set", "geometry.spacing=0.5", "-ngf_quiet"])
    assert r.returncode == 0, r.stderr
    import json
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    assert abs(s["Q_star"] / 0.3 - 1) < 1e-4
    assert s["control"]["Q_star_target"] == 0.3 and s["theta_deg"] == s["control"]["theta_deg"]
    # the final line reports the whole search, not its last solve
    c = s["control"]
    assert c["snes_its_total"] == sum(h["snes_its"] for h in c["history"])
    # every solve of the search names its stages' phases, and they add up to its steps
    for h in c["history"]:
        phases = re.findall(r"\b(?:newton|ptc)(?: \[[^]]*\])? (\d+)", h["stages"])
        assert phases and sum(map(int, phases)) == h["snes_its"], h
    assert c["snes_its_total"] > s["solver"]["snes_its_total"]
    line = next(ln for ln in r.stdout.splitlines() if ln.startswith("ngfpetsc: flow-rate"))
    assert f"after {c['iterations']} solves" in line
    assert f"{c['snes_its_total']} Newton iterations" in line


def test_fine_grid_search_starts_from_the_coarse_grid_angle():
    # W = H = 8 at 0.5 d has a 1 d grid-sequence level: the search runs there first
    sc = scene_from_dict({"geometry": {"W": 8.0, "H": 8.0, "spacing": 0.5},
                          "control": {"Q_star": 0.8}})
    sol = solve_flow_rate(sc, verbose=False)
    assert sol.converged
    q = sol.flow_rate()
    assert abs(q / 0.8 - 1) < 1e-4
    spacings = [h["spacing"] for h in sol.control["history"]]
    assert spacings[0] == [1.0, 1.0] and spacings[-1] == [0.5, 0.5]
    assert sol.control["solves_on_scene_grid"] == spacings.count([0.5, 0.5])
    again, _ = solved(scene(W=8.0, H=8.0, spacing=0.5, theta=sol.control["theta_deg"]))
    assert math.isclose(again.flow_rate(), q, rel_tol=1e-7)


def test_no_grid_sequence_on_the_command_line_also_keeps_the_search_on_the_scene_grid():
    """Issue: flow-rate control read grid_sequence from the scene alone, so
    -ngf_grid_sequence none (which wins over the scene everywhere else) still ran the search
    on the coarse grid first."""
    from petsc4py import PETSc
    sc = scene_from_dict({"geometry": {"W": 8.0, "H": 8.0, "spacing": 0.5},
                          "control": {"Q_star": 0.8}})
    opts = PETSc.Options()
    opts["ngf_grid_sequence"] = "none"
    try:
        sol = solve_flow_rate(sc, verbose=False)
    finally:
        del opts["ngf_grid_sequence"]
    assert sol.converged
    assert {tuple(h["spacing"]) for h in sol.control["history"]} == {(0.5, 0.5)}


def test_a_target_below_what_converges_gets_the_smallest_rate_reached(tmp_path):
    """Issue: control.Q_star = 1e-6 on W = 19, H = 20 ended in DIVERGED_FNORM_NAN. The NaN came
    from the guess (a column stopped entirely by the wall drag: g at the floor, 1e-308) and
    from |grad v| g underflowing in the Jacobian; now the search reports how far it got."""
    from conftest import ROOT, run_cli
    scene = tmp_path / "q.toml"
    text = (ROOT / "runs" / "paper" / "fig2_theta28.0.toml").read_text()
    scene.write_text(text.replace("theta_deg = 28.0", "Q_star = 1e-6"))
    r = run_cli(["run", str(scene), "--out", str(tmp_path / "o"), "--no-plot",
                 "--set", "geometry.spacing=1"])
    assert r.returncode == 4, r.stderr
    assert "NAN" not in r.stderr and "RuntimeWarning" not in r.stderr
    assert "the smallest Q* reached is" in r.stderr and "yield angle" in r.stderr
