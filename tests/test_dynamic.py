"""The dynamic form (PETSc TS): relaxes to a steady state, does not depend on t_0, and its
steady state is a root of the dynamic form's steady equations."""
import numpy as np
import pytest

from conftest import scene, solved
from ngfpetsc.grid import V
from ngfpetsc.output import collect


@pytest.fixture(scope="module")
def relaxed():
    out = {}
    for t0 in (1.0, 10.0):
        sc = scene(W=6.0, H=8.0, spacing=0.5, theta=28.0, effects={"form": "dynamic", "t0": t0})
        out[t0] = solved(sc)
    return out


def test_dynamic_form_relaxes_to_a_steady_state(relaxed):
    sol, u = relaxed[1.0]
    d = sol.dynamic
    assert d["t_end_over_t0"] == pytest.approx(1000.0)
    # |t_0 d ln g / dt| at the end: the slowest relaxation rate of the linearised dynamic form
    # is O(0.01) per t_0 here, so after 1000 t_0 any transient has decayed below 1e-4 of its
    # start; 1e-6 leaves a margin above what BDF's error control (1e-4) lets through
    assert d["rate_max"] < 1e-6
    # the end state is a root of the dynamic form's steady equations (pointwise, at the size
    # of the remaining rate)
    assert sol.pointwise_error < 1e-5
    assert np.all(u[..., V] >= 0)


def test_dynamic_form_does_not_depend_on_t0(relaxed):
    # t_0 only rescales time; both runs integrate to 1000 t_0 with the same relative tolerances
    (_, a), (_, b) = relaxed[1.0], relaxed[10.0]
    assert np.allclose(a[..., V], b[..., V], rtol=1e-5, atol=1e-9 * a[..., V].max())


def test_dynamic_and_steady_forms_differ_but_stay_close(relaxed):
    sol, _ = relaxed[1.0]
    steady, _ = solved(scene(W=6.0, H=8.0, spacing=0.5, theta=28.0))
    rel = sol.flow_rate() / steady.flow_rate() - 1.0
    assert rel == pytest.approx(sol.dynamic["steady_form"]["Q_star_relative_difference"], abs=1e-9)
    # two different laws (k(mu) g + b mu g^2 / sqrt(P) versus c(mu) (g - g_loc)) with the same
    # homogeneous flowing solution g_loc: close, but not equal
    assert 1e-3 < abs(rel) < 0.3


def test_newton_on_the_dynamic_forms_steady_equations_finds_the_time_integrations_end(relaxed):
    """Two independent routes to the dynamic form's steady state with friction walls: its
    steady rows solved by Newton straight from the steady form's solution (no time
    integration), and the TS run to 1000 t_0. Same state: Q* to 1e-6 relative (the TS end
    rate is below 1e-6, its error control 1e-4 of a decaying transient), v everywhere to 1e-5
    of max v. The 6-9 % offset between the forms is therefore the equations', not the
    integration's."""
    from ngfpetsc import config
    from ngfpetsc.newton import Run
    from ngfpetsc.output import gather_state
    from ngfpetsc.strategy import Strategy
    ts, u_ts = relaxed[1.0]
    steady, _ = solved(scene(W=6.0, H=8.0, spacing=0.5, theta=28.0))
    dyn = scene(W=6.0, H=8.0, spacing=0.5, theta=28.0, effects={"form": "dynamic"})
    strategy = Strategy(config.read(dyn.solver))
    problem = strategy.problem(dyn, steady.grid)
    assert problem.dynamic
    sol = strategy.solve_level(problem, steady.X.copy(), verbose=False,
                               allow_continuation=False, run=Run())
    assert sol.converged, sol.reason
    q_newton, q_ts = sol.flow_rate(), ts.flow_rate()
    assert abs(q_newton / q_ts - 1.0) < 1e-6, (q_newton, q_ts)
    assert abs(q_newton / steady.flow_rate() - 1.0) > 1e-3      # and not the steady form's
    u = gather_state(sol.grid, sol.X)
    assert np.abs(u[..., V] - u_ts[..., V]).max() < 1e-5 * u_ts[..., V].max()


def test_implicit_steps_with_the_multigrid_give_the_lu_end_state():
    # The mg preset's implicit steps use GMRES + the Galerkin multigrid (here forced onto a
    # small grid: 3 levels); each step's Newton iteration converges to the SNES tolerances
    # either way, so the two end states agree far inside BDF's own error (1e-4).
    forced = {"pc_gmg_direct_points": 10, "pc_gmg_coarse_points": 30}
    ends = {}
    for preset in ("mg", "lu"):
        sc = scene(W=6.0, H=8.0, spacing=0.5, theta=28.0, effects={"form": "dynamic"},
                   solver={"preset": preset, "options": forced})
        sol, u = solved(sc)
        ends[preset] = (sol.dynamic["steps"], u, collect(sol)["walls"])
    (steps_mg, a, walls_mg), (steps_lu, b, walls_lu) = ends["mg"], ends["lu"]
    assert steps_mg == steps_lu
    assert np.allclose(a[..., V], b[..., V], rtol=1e-8, atol=1e-12 * b[..., V].max())
    # the sticking wall nodes sit exactly on v = 0 with either (GMRES leaves +-1e-20 there,
    # which the stick/slip split would count as slip)
    split = ("n_stick", "n_slip", "stick_from_depth", "slip_to_depth")
    assert walls_lu["left"]["n_stick"] > 0
    assert [walls_mg["left"][k] for k in split] == [walls_lu["left"][k] for k in split]


def test_an_end_state_that_is_not_steady_is_not_converged():
    """Issue: effects.t_end = 2 reported 'converged' (exit 0) with |t_0 d ln g/dt| = 3e-2 at
    the end; converged must mean steady to dynamic.STEADY_RATE."""
    from ngfpetsc.dynamic import STEADY_RATE
    from ngfpetsc.solver import solve
    sol = solve(scene(W=6.0, H=8.0, spacing=0.5, theta=28.0,
                      effects={"form": "dynamic", "t_end": 2.0}), verbose=False)
    assert sol.dynamic["rate_max"] > STEADY_RATE
    assert not sol.converged and sol.reason.startswith("not steady at t_end = 2 t_0")
