"""Regression values of the paper's scenes: a change of the scheme shows up here, and updating
the stored numbers is then a deliberate act (with the reason in the commit).

Tolerances from the grid-error analysis (runs/accuracy/results/order_study.md): at 0.5 d the
grid error of Q* at W = 19, 28 deg is 2.2e-3 relative to its Richardson limit, that of v_max
3.5e-3; the solver's own noise (pointwise_rtol 1e-9, rank counts, BLAS) is below 1e-10. A
relative tolerance of 1e-6 therefore passes any change of the solution path and fails any
change of the discrete equations larger than a thousandth of their 0.5 d grid error. The angle
for Q* = 91 is found to the flow-rate control's rtol 1e-4 on Q*, about 1e-4 deg (d ln Q* /
d theta is about 1 per degree there), so 3e-4 deg passes any change of the search's path; its
1 d grid error is about 7e-4 deg with the wall's traction ratio (the 23.713909 stored here
against 23.714561 on 0.5 d, docs/figures/figures.json, fig3; 3e-4 deg with the one-sided
difference at the walls, whose 1 d angle was 23.714352; the nodal form's 23.7053 was 7e-3 deg
off), so the test fails any change of the scheme that moves the 1 d angle by half its own grid
error.
"""
from __future__ import annotations

import pytest

from conftest import ROOT

PAPER = ROOT / "runs" / "paper"
REL = 1e-6

# Q* and v_max at 0.5 d with the second-order scheme (cell-mean sqrt(P), face stress ratio,
# the wall's traction ratio; 28 deg also order_study.md, ladder iso, 0.5 d). With the one-sided
# difference at the walls (``solver.wall_stress_ratio = "one_sided"``) they were 11.5504579564,
# 2.47104091 and 4.47286472927, 1.11166756 (runs/validation/results/stress_ratio.md); the
# nodal stress ratio gave 4.44959464969 and 1.09544736 at 26.1 deg, 0.30 % and 1.1 % below
# the grid limits 4.46290 and 1.1080 (stress_ratio.md), where these are 0.38 % and 0.42 % above.
PAPER_05 = {
    "fig2_theta28.0.toml": (11.5600943171, 2.47234459),
    "fig2_theta26.1.toml": (4.47963296186, 1.11271439),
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
    assert sol.control["theta_deg"] == pytest.approx(23.713909, abs=3e-4)
    assert sol.flow_rate() == pytest.approx(91.0, rel=1e-4)


def test_the_wide_channel_v_max_at_half_a_grain_is_within_its_grid_error():
    """W = 142, H = 140 at Q* = 4.4 (21.6996 deg), 0.5 d: v_max against the grid limit 0.48568
    of runs/validation/results/vmax_surface.md (the nodal stress ratio's ladder has the same
    limit, 0.48567). The 0.5 d grid error is 5.4e-4 relative with the face stress ratio and
    converges at order 1.6 to 1.7; the nodal form was 0.91 % low (an independent solver 0.04 %
    from the limit). 2e-3 passes the first with a margin for the limit's own uncertainty
    (its last difference 5.6e-5) and fails the second."""
    from ngfpetsc.output import collect
    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import solve
    sol = solve(load_scene(PAPER / "fig3_w142_theta21.75.toml",
                           ["geometry.spacing=0.5", "control.theta_deg=21.6996"]), verbose=False)
    assert sol.converged, sol.reason
    v_max = collect(sol)["scalars"]["v_max"]
    assert abs(v_max / 0.48568 - 1.0) < 2e-3, v_max


def test_the_paper_scenes_q_converges_at_second_order_on_the_finest_levels():
    """Issue 25, item 1: the observed order of Q* at W = 19, 28 deg from 0.25, 0.125 and
    0.0625 d is at least 1.7 (the design order 2; 1.89 with the wall's traction ratio, 1.64
    with the one-sided difference at the walls, runs/accuracy/results/order_study.md)."""
    import math
    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import solve
    Q = []
    for h in (0.25, 0.125, 0.0625):
        sol = solve(load_scene(PAPER / "fig2_theta28.0.toml", [f"geometry.spacing={h}"]),
                    verbose=False)
        assert sol.converged, sol.reason
        Q.append(sol.flow_rate())
    order = math.log2((Q[0] - Q[1]) / (Q[1] - Q[2]))
    assert 1.7 <= order <= 2.3, (Q, order)
