"""flow.png: the static case says so without warnings; the flowing case's axes carry round
ticks and the decades that hold information."""
import warnings

import numpy as np

from conftest import scene
from ngfpetsc.output import collect
from ngfpetsc.plotting import DECADES, _flow_panels, flow_figure
from ngfpetsc.solver import solve


def test_a_static_scene_is_drawn_as_no_flow_without_warnings(tmp_path):
    sol = solve(scene(W=6.0, H=5.0, spacing=0.5, theta=20.0), verbose=False)
    assert sol.static
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # the old log axis of zeros warned here
        flow_figure(sol.scene, collect(sol), tmp_path / "flow.png")
    assert (tmp_path / "flow.png").stat().st_size > 0


def test_the_flow_panels_have_round_ticks_and_eight_decades():
    sol = solve(scene(W=6.0, H=5.0, spacing=0.5), verbose=False)
    data = collect(sol)
    fig = _flow_panels(sol.scene, data)
    field, _, semilog = fig.axes[:3]
    lo, hi = semilog.get_xlim()
    assert np.isclose(hi / lo, 2 * 10.0 ** DECADES)
    assert np.isclose(hi, 2 * data["v"].max())
    colorbar = fig.axes[3]
    ticks = colorbar.get_yticks()
    step = np.diff(ticks)
    assert np.allclose(step, step[0])                    # evenly spaced
    mantissa = step[0] / 10.0 ** np.floor(np.log10(step[0]))
    assert any(np.isclose(mantissa, m) for m in (1.0, 2.0, 2.5, 5.0))   # a round step
    assert ticks[0] == 0.0
