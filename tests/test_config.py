"""The solver configuration: one table, one direction (code < scene < command line)."""
import pytest
from petsc4py import PETSc

from ngfpetsc import config
from ngfpetsc.scene import SCHEMA


def test_precedence_code_then_scene_then_command_line():
    opts = PETSc.Options()
    assert config.read({}).max_it == SCHEMA["solver"]["max_it"][1]       # the scene default
    assert config.read({"max_it": 17}).max_it == 17                       # the scene's value
    opts.setValue("ngf_max_it", "23")
    try:
        assert config.read({"max_it": 17}).max_it == 23                   # the command line
    finally:
        opts.delValue("ngf_max_it")
    assert config.read({}).ptc_power == 2.0 and config.read({}).ptc_dtau0 is None
    assert config.read({}).ptc_max_growth is None and config.read({}).guess_floor == 1e-12


@pytest.mark.parametrize("name", config.DEEP_TAIL_OPTIONS)
def test_a_pseudo_time_rule_given_switches_the_deep_tail_rule_off(name):
    """The deep-tail rule replaces -ngf_ptc_power, -ngf_ptc_max_growth and -ngf_guess_floor
    where it applies; one of them given means a rule to measure as given (the rule off),
    unless -ngf_deep_tail_rule is given as well."""
    opts = PETSc.Options()
    assert config.read({}).deep_tail_rule
    opts.setValue("ngf_" + name, {"guess_floor": "1e-16"}.get(name, "3"))
    try:
        assert not config.read({}).deep_tail_rule
        opts.setValue("ngf_deep_tail_rule", "1")
        assert config.read({}).deep_tail_rule
    finally:
        opts.delValue("ngf_" + name)
        opts.delValue("ngf_deep_tail_rule")


def test_a_value_outside_the_choices_names_the_option():
    opts = PETSc.Options()
    opts.setValue("ngf_linesearch", "armijo")
    try:
        with pytest.raises(config.OptionError, match="-ngf_linesearch: 'armijo'"):
            config.read({})
    finally:
        opts.delValue("ngf_linesearch")


def test_help_shows_the_defaults_the_code_uses():
    # -help is printed from the same table that read() fills the configuration from
    cfg = config.read({})
    text = config.help_text()
    for o in config.OPTIONS:
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(f"-ngf_{o.name} "))
        value = getattr(cfg, o.name)
        if o.shown_default is None:
            shown = line.split("<", 1)[1].split(">", 1)[0]
            expect = {True: "1", False: "0"}.get(value, f"{value:g}" if isinstance(value, float)
                                                  else str(value))
            assert shown == expect or shown.endswith(f"(default {value})"), (line, value)


def _solve_with(options: dict):
    """W = 6, H = 8 at 0.25 d (the nodal 0.5 d level, then the second-order equations on
    0.25 d from its interpolation), with PETSc options set."""
    from conftest import petsc_options, scene
    from ngfpetsc import solver
    with petsc_options(options):
        sc = scene(W=6.0, H=8.0, spacing=0.25, solver={"preset": "lu", "continuation": "none"})
        return solver.solve(sc, verbose=False)


def test_each_role_reads_its_own_options_prefix_and_the_unprefixed_ones():
    # -coarse_* reaches the coarser grid levels only; an unprefixed option reaches every run,
    # and on a coarse level its -coarse_ version wins.
    assert _solve_with({}).converged
    sol = _solve_with({"coarse_snes_max_it": "1"})
    assert not sol.converged and "at stage 1 of" in sol.reason
    sol = _solve_with({"snes_max_it": "1"})
    assert not sol.converged and "at stage 1 of" in sol.reason
    sol = _solve_with({"snes_max_it": "1", "coarse_snes_max_it": "100"})
    # (the second-order attempt from the interpolated start, then the nodal route: abandoned)
    stages = [r["converged"] for r in sol.levels if not r.get("abandoned")]
    assert not sol.converged and stages == [True, False]
    assert "at stage 2 of 2" in sol.reason      # the last stage failing names itself too
    assert sol.levels[0]["snes_its"] > 1


def test_the_initial_guess_is_read_once_scene_then_command_line():
    """Issue 26: guess.initial_guess read solver.initial_guess from the scene itself; it is
    a configuration entry now (scene key < -ngf_initial_guess), passed to the guess."""
    assert config.read({}).initial_guess == "column"
    assert config.read({"initial_guess": "uniform"}).initial_guess == "uniform"
    opts = PETSc.Options()
    opts.setValue("ngf_initial_guess", "zero_velocity")
    try:
        assert config.read({"initial_guess": "uniform"}).initial_guess == "zero_velocity"
    finally:
        opts.delValue("ngf_initial_guess")


def test_the_wall_treatment_and_iterate_rule_come_from_the_configuration():
    """Issue 26 item 3: the problem read solver.complementarity and solver.iterates from the
    scene, so -ngf_complementarity / -ngf_iterates did not exist; now the strategy passes
    them from the configuration (scene key < command line), and the problem takes them as
    arguments. W = 6, H = 8, friction walls at 0.25 d: SNESVI phases only with "vi"."""
    from conftest import scene
    from ngfpetsc import solver
    from ngfpetsc.problem import HeapFlowProblem
    from ngfpetsc.solver import scene_grid
    from ngfpetsc.strategy import Strategy

    def walls_of(options, solver_keys):
        opts = PETSc.Options()
        for k, v in options.items():
            opts.setValue(k, v)
        try:
            sc = scene(W=6.0, H=8.0, spacing=0.25, solver={"preset": "lu", **solver_keys})
            sol = solver.solve(sc, verbose=False)
        finally:
            for k in options:
                opts.delValue(k)
        assert sol.converged
        return {p.get("walls", "rows") for lv in sol.levels for p in lv["phases"]}, \
            sol.flow_rate()

    rows, q_rows = walls_of({}, {})
    vi, q_vi = walls_of({"ngf_complementarity": "vi"}, {})
    assert rows == {"rows"} and vi == {"snesvi"}
    assert abs(q_vi - q_rows) <= 1e-8 * q_rows           # the same discrete solution
    assert walls_of({"ngf_complementarity": "semismooth"},
                    {"complementarity": "vi"})[0] == {"rows"}   # the command line wins
    sc = scene(W=6.0, H=8.0, spacing=0.5, solver={"iterates": "extended"})
    grid = scene_grid(sc, 8.0, 0.5, 0.5)
    assert HeapFlowProblem(sc, grid).keep_physical       # the scene key is not the problem's
    assert not Strategy(config.read(sc.solver)).problem(sc, grid).keep_physical
    opts = PETSc.Options()
    opts.setValue("ngf_iterates", "physical")
    try:
        assert Strategy(config.read(sc.solver)).problem(sc, grid).keep_physical
    finally:
        opts.delValue("ngf_iterates")


def test_the_direct_solve_limit_is_read_under_the_roles_prefix():
    """Issue: ``multigrid.factorise_instead`` read -pc_gmg_direct_points unprefixed only, so
    -coarse_pc_gmg_direct_points was ignored (and reported unused). W = 19, H = 20, 0.125 d on
    the half width: the 0.25 d level (3159 points, at most 5000) is factorised (one Krylov step
    per Newton step); with the coarse limit at 0 it runs the multigrid inside GMRES (several),
    while the scene's grid (12397 points) has the multigrid either way."""
    from conftest import scene
    from ngfpetsc import solver

    def krylov_per_step(options):
        opts = PETSc.Options()
        for k, v in options.items():
            opts.setValue(k, v)
        try:
            sol = solver.solve(scene(W=19.0, H=20.0, spacing=0.125, theta=28.0), verbose=False)
        finally:
            for k in options:
                opts.delValue(k)
        assert sol.converged
        return {lv["spacing"][0]: lv["ksp_per_step"] for lv in sol.levels if lv["snes_its"]}

    plain = krylov_per_step({})
    assert max(plain[0.25]) == 1 and max(plain[0.125]) > 1
    lowered = krylov_per_step({"coarse_pc_gmg_direct_points": "0"})
    assert max(lowered[0.25]) > 1 and max(lowered[0.125]) > 1


def test_stages_that_only_start_the_next_stop_at_the_intermediate_tolerance():
    # the 0.5 d level (and, with -ngf_second_order_start nodal, the nodal 0.25 d stage) stop
    # at -ngf_intermediate_rtol (3e-3), the last stage at the scene's 1e-9; the same final
    # equations to 1e-9 give the same Q* as converging every stage to 1e-9, with fewer Newton
    # iterations
    loose, tight = _solve_with({}), _solve_with({"ngf_intermediate_rtol": "1e-9"})
    nodal = _solve_with({"ngf_second_order_start": "nodal"})
    assert loose.converged and tight.converged and nodal.converged
    assert [lv["spacing"] for lv in loose.levels] == [[0.5, 0.5], [0.25, 0.25]]
    assert [lv["spacing"] for lv in nodal.levels] == [[0.5, 0.5], [0.25, 0.25], [0.25, 0.25]]
    for sol in (loose, nodal):
        assert "source_sqrt_P" in sol.levels[-1] and "source_sqrt_P" not in sol.levels[-2]
        assert all(r["pointwise_error"] < 3e-3 for r in sol.levels[:-1])
        assert sol.levels[-1]["pointwise_error"] < 1e-9
    assert all(r["pointwise_error"] < 1e-9 for r in tight.levels)
    assert loose.snes_its_total < tight.snes_its_total
    q_loose, q_tight = loose.flow_rate(), tight.flow_rate()
    assert abs(q_loose - q_tight) < 1e-7 * q_tight
    # both routes solve the same second-order equations to 1e-9
    assert abs(nodal.flow_rate() - q_tight) < 1e-7 * q_tight


def test_a_warm_start_converges_its_nodal_stage_before_the_cell_mean_stage():
    # A warm start's PTC reaches 3e-3 pointwise in a step or two with the flowing layer still
    # off (W = 142, H = 140, 1 d, 23.5 -> 23 deg: |F| = 0.35), and the cell-mean stage does not
    # recover from there: the nodal stage converges to the scene's tolerance.
    from conftest import scene
    from ngfpetsc.solver import solve
    first = solve(scene(W=6.0, H=8.0, spacing=0.5, theta=27.0), verbose=False)
    warm = solve(scene(W=6.0, H=8.0, spacing=0.5, theta=26.0), X0=first.X, verbose=False)
    assert warm.converged and [r.get("warm_start", False) for r in warm.levels] == [True, False]
    assert all(r["pointwise_error"] < 1e-9 for r in warm.levels)


def test_options_that_would_solve_on_other_grids_are_refused_with_the_reason():
    with pytest.raises(config.OptionError, match="-snes_grid_sequence"):
        _solve_with({"snes_grid_sequence": "1"})
    # PCMG from the DMDA's own coarsening: 25 x 32 points (0.25 d), 13 x 16 (0.5 d) do not halve
    with pytest.raises(config.OptionError, match="-pc_type mg -pc_mg_levels 2"):
        _solve_with({"pc_type": "mg", "pc_mg_levels": "2", "ksp_type": "gmres"})


def test_a_growth_cap_below_one_is_refused_and_a_given_cap_is_read():
    from conftest import petsc_options
    with petsc_options({"ngf_ptc_max_growth": "0.5"}):
        with pytest.raises(config.OptionError, match="-ngf_ptc_max_growth"):
            config.read({})
    with petsc_options({"ngf_ptc_max_growth": "4"}):
        assert config.read({}).ptc_max_growth == 4.0


def test_the_late_growth_floor_reaches_the_deep_tail_rule_and_is_off_by_default():
    """``-ngf_ptc_late_min_growth`` (measured and not kept: docs/numerics.md) is added to the
    deep-tail rule without switching it off, and acts from the rule's late dtau."""
    from conftest import petsc_options, scene
    from ngfpetsc.newton import Run, _pseudo_time
    from ngfpetsc.problem import HeapFlowProblem
    from ngfpetsc.pseudo_transient import DEEP_TAIL_RULE
    from ngfpetsc.solver import scene_grid
    sc = scene(W=6.0, H=8.0, spacing=1.0)
    problem = HeapFlowProblem(sc, scene_grid(sc, 8.0, 1.0, 1.0))
    default = _pseudo_time(problem, config.read({}), Run(deep_tail=True))
    assert default.late_min_growth == 0.0 and default.late_dtau == DEEP_TAIL_RULE["ptc_late_dtau"]
    with petsc_options({"ngf_ptc_late_min_growth": "3"}):
        cfg = config.read({})
        assert cfg.deep_tail_rule
        ser = _pseudo_time(problem, cfg, Run(deep_tail=True))
    assert ser.late_min_growth == 3.0 and ser.late_dtau == DEEP_TAIL_RULE["ptc_late_dtau"]
    ser.dtau, ser.last = 1e3, 1.0
    assert ser.update(2.0) == 3e3       # the residual doubled: SER alone would halve dtau
    ser.dtau, ser.last = 100.0, 1.0     # below the late dtau the floor does not act
    assert ser.update(2.0) == 50.0
    default.dtau, default.last = 1e3, 1.0
    assert default.update(2.0) == 500.0


def test_a_solve_that_starts_others_keeps_its_nodal_state():
    """The scene's grid goes straight to the second-order equations from the interpolated
    coarser solution, so it has no nodal state; a solve whose state will start others
    (sweeps, flow-rate control, fits, studies) keeps the nodal stage, the start a warm start
    needs (``Solution.start_state``), and reaches the same solution."""
    from conftest import scene
    from ngfpetsc.solver import solve
    sc = scene(W=6.0, H=8.0, spacing=0.25)
    direct, kept = solve(sc, verbose=False), solve(sc, verbose=False, starts_others=True)
    assert direct.converged and kept.converged
    assert direct.nodal_X is None and direct.start_state is direct.X
    assert kept.nodal_X is not None and kept.start_state is kept.nodal_X
    assert len(kept.levels) == len(direct.levels) + 1
    assert abs(kept.flow_rate() / direct.flow_rate() - 1) < 1e-8
    # the nodal state it hands on is converged like a warm start's nodal stage, not only to
    # the intermediate 3e-3: from that looser state the W = 142, Q* = 4.4 control's 1 d warm
    # starts took 106 Newton steps where they take 34 (docs/numerics.md, "Grid sequencing")
    assert kept.levels[-2]["pointwise_error"] < 1e-9
