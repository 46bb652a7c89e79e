"""Regression values of the paper's scenes: a change of the scheme shows up here, and updating
the stored numbers is then a deliberate act (with the reason in the commit).

Tolerances from the grid-error analysis (docs/accuracy.md, runs/accuracy/results/w19.md): at
0.5 d the grid error of Q* at W = 19, 28 deg is 7e-5 relative to its Richardson limit, that of
v_max 1 %; the solver's own noise (pointwise_rtol 1e-9, rank counts, BLAS) is below 1e-10. A
relative tolerance of 1e-6 therefore passes any change of the solution path and fails any
change of the discrete equations larger than a seventieth of their 0.5 d grid error. The angle
for Q* = 91 is found to the flow-rate control's rtol 1e-4 on Q*, about 1e-4 deg (d ln Q* /
d theta is about 1 per degree there); its 1 d grid error is about 7e-3 deg (the 23.7053 stored
here against 23.7121 on 0.5 d, docs/figures/figures.json, fig3), so 3e-4 deg passes the first
and fails a scheme change of a twentieth of the second.
"""
from __future__ import annotations

import pytest

from conftest import ROOT

PAPER = ROOT / "runs" / "paper"
REL = 1e-6

# Q* and v_max at 0.5 d. 28 deg: runs/accuracy/results/order_study.md (ladder iso, 0.5 d,
# 11.533522982 and 2.4401893). 26.1 deg: recorded with the cell-mean sqrt(P) scheme.
PAPER_05 = {
    "fig2_theta28.0.toml": (11.5335229818, 2.44018929),
    "fig2_theta26.1.toml": (4.44959464969, 1.09544736),
}


@pytest.mark.parametrize("scene_file", sorted(PAPER_05))
def test_paper_scene_at_half_a_grain(scene_file):
    from ngfpetsc.output import collect
    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import solve
    sol = solve(load_scene(PAPER / scene_file, ["geometry.spacing=0.5"]), verbose=False)
    assert sol.converged, sol.reason
    s = collect(sol)["scalars"]
    Q, v_max = PAPER_05[scene_file]
    assert s["Q_star"] == pytest.approx(Q, rel=REL)
    assert s["v_max"] == pytest.approx(v_max, rel=REL)


def test_the_angle_for_q_91_on_the_coarse_grid():
    from ngfpetsc.flow_control import solve_flow_rate
    from ngfpetsc.scene import load_scene
    sol = solve_flow_rate(load_scene(PAPER / "fig3_w142_Q91.toml", ["geometry.spacing=1"]),
                          verbose=False)
    assert sol.converged, sol.reason
    assert sol.control["theta_deg"] == pytest.approx(23.705275, abs=3e-4)
    assert sol.flow_rate() == pytest.approx(91.0, rel=1e-4)
