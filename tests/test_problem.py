"""The problem builds exactly the terms a scene switches on (the table of ngfpetsc.problem),
and a study can put its own term in place of one (``replace_terms``) without patching."""
import numpy as np
import pytest

from conftest import scene
from ngfpetsc import momentum
from ngfpetsc.grid import V
from ngfpetsc.guess import initial_guess
from ngfpetsc.problem import HeapFlowProblem, term_name
from ngfpetsc.solver import scene_grid

BULK = ["gravity_load", "shear_flux", "floor_no_slip", "nonlocal_diffusion", "local_relaxation"]


def terms_of(sc, **kw):
    g = sc.geometry
    return [term_name(t) for t in HeapFlowProblem(sc, scene_grid(sc, g.H, g.dx, g.dz), **kw).terms]


def test_each_scene_gets_exactly_the_terms_it_switches_on():
    from ngfpetsc.mms import manufactured_source
    from ngfpetsc.problem import TERM_NAMES
    assert term_name(manufactured_source(None)) in TERM_NAMES
    assert terms_of(scene(walls="frictionless")) == BULK + ["pole_free_weight"]
    assert terms_of(scene()) == BULK + ["coulomb_traction", "pole_free_weight",
                                        "semismooth_complementarity"]
    assert terms_of(scene(), wall_treatment="vi") == BULK + ["coulomb_traction",
                                                             "pole_free_weight"]
    assert terms_of(scene(walls="no_slip")) == BULK + ["pole_free_weight", "no_slip"]
    local = scene(effects={"rheology": "local", "local_eps": 1e-2})
    assert terms_of(local) == BULK[:3] + ["local_fluidity", "regularised_coulomb"]


def _rows(problem, X):
    p, _ = problem.evaluate(X)
    return p.owned_rows(p.R).copy()


def test_a_replaced_term_is_used_in_its_place_and_an_unknown_name_is_refused():
    sc = scene(W=4.0, H=5.0, spacing=0.5)
    grid = scene_grid(sc, 5.0, 0.5, 0.5)
    plain = HeapFlowProblem(sc, grid)
    X = initial_guess(plain)

    def doubled_load(p, coo=None):
        momentum.gravity_load(p, coo)
        momentum.gravity_load(p, coo)

    doubled = HeapFlowProblem(sc, grid, replace_terms={"gravity_load": doubled_load})
    p, _ = plain.evaluate(X)
    load = -p.phi * np.sin(p.theta) * p.area(p.own).reshape(p.ym, p.xm)
    diff = _rows(doubled, X) - _rows(plain, X)
    # the v rows differ by one more load exactly (up to the rounding of the sums); g rows not
    assert np.allclose(diff[..., V], load, rtol=1e-12, atol=1e-14 * np.abs(load).max())
    assert np.all(diff[..., 1] == 0.0)
    with pytest.raises(ValueError, match="no term is called gravity"):
        HeapFlowProblem(sc, grid, replace_terms={"gravity": doubled_load})
    # a term of the table that this problem does not have (frictionless walls: no traction;
    # the SNESVI fallback: no semismooth rows) is skipped, not an error
    skipped = HeapFlowProblem(scene(walls="frictionless"), grid,
                              replace_terms={"coulomb_traction": doubled_load})
    assert doubled_load not in skipped.terms


def test_a_solve_record_is_frozen_and_a_discarded_attempt_keeps_no_state():
    """Issue 26 item 4: Solution was written after creation by the strategy, the solver,
    flow-rate control and the dynamic form, and the record of a failed warm start kept the
    vector the solver had destroyed. The verdict and state are frozen now (a changed verdict
    is a new record), the bookkeeping is the strategy's log, and the failed warm start's
    record has no state."""
    import dataclasses
    from ngfpetsc import config, solver
    from ngfpetsc.newton import newton
    from ngfpetsc.strategy import Strategy
    sc = scene(W=4.0, H=5.0, spacing=0.5)
    sol = solver.solve(sc, verbose=False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        sol.converged = False
    assert sol.snes_its_total == sum(r["snes_its"] for r in sol.levels) > 0

    def warm_fails(problem, X, cfg, verbose, run):
        return newton(problem, X, cfg, verbose, dataclasses.replace(run, max_it=1)
                      if run.label == "[warm start] " else run)

    start = sol.X.copy()
    start.scale(1.05)                 # 5 % off in ell and ln g: not one Newton step away
    before = start.copy()
    strategy = Strategy(config.read(sc.solver), newton=warm_fails)
    failed = solver._warm_start(sc, sol.grid, start, strategy, verbose=False)
    assert not failed.converged and failed.X is None and failed.snes_its == 1
    before.axpy(-1.0, start)
    assert before.norm() == 0.0       # the start given is the caller's, untouched


def test_a_direct_solve_factorises_the_equations_own_pattern():
    """The DMDA's matrix holds the 9-point box of both fields (18 entries a row), the
    equations about 10: a factorisation treats the box's zeros as entries (the local law's
    eps continuation on W = 19, 0.125 d spent 14 of its 21 s factorising). The direct solves,
    and the Newton phases of every preset, get a matrix with exactly the Jacobian's pattern:
    the same entries, fewer nonzeros; a PTC phase of an iterative solve keeps the box."""
    from petsc4py import PETSc
    from ngfpetsc.linesearch import MeritLineSearch
    from ngfpetsc.newton import _make_snes
    from ngfpetsc.options import OptionsScope, preset
    from ngfpetsc.pseudo_transient import SER
    sc = scene(W=6.0, H=8.0, spacing=0.5, solver={"preset": "lu"})
    grid = scene_grid(sc, 8.0, 0.5, 0.5)
    problem = HeapFlowProblem(sc, grid)
    X = initial_guess(problem)
    box = grid.da.createMatrix()
    problem.jacobian(None, X, box, box)
    sparse = problem.pattern_matrix(X)
    problem.jacobian(None, X, sparse, sparse)
    n_box, n_sparse = box.getInfo()["nz_used"], sparse.getInfo()["nz_used"]
    assert n_sparse < 0.75 * n_box
    diff = box.copy()
    diff.axpy(-1.0, sparse, structure=PETSc.Mat.Structure.SUBSET_NONZERO_PATTERN)
    assert diff.norm(PETSc.NormType.FROBENIUS) == 0.0
    with OptionsScope(preset("lu")):          # the SNES of an LU run gets the pattern's matrix
        _, _, J = _make_snes(problem, MeritLineSearch(problem), None, X)
        assert J.getInfo()["nz_allocated"] == sparse.getInfo()["nz_allocated"]
    with OptionsScope(preset("mg")):
        # a Newton phase of the multigrid gets the pattern's matrix too, a PTC phase the box
        # (the cold start's PTC needs the box's fill in ILU(0) and the Galerkin products)
        _, _, J = _make_snes(problem, MeritLineSearch(problem), None, X)
        assert J.getInfo()["nz_allocated"] == sparse.getInfo()["nz_allocated"]
        _, _, J = _make_snes(problem, MeritLineSearch(problem), SER(), X)
        assert J.getInfo()["nz_allocated"] == box.getInfo()["nz_allocated"]
    with OptionsScope(preset("fieldsplit_hypre")):       # and so for the field split
        _, _, J = _make_snes(problem, MeritLineSearch(problem), None, X)
        assert J.getInfo()["nz_allocated"] == sparse.getInfo()["nz_allocated"]
        _, _, J = _make_snes(problem, MeritLineSearch(problem), SER(), X)
        assert J.getInfo()["nz_allocated"] == box.getInfo()["nz_allocated"]


def test_finite_difference_jacobian_options_still_reach_the_snes(monkeypatch):
    """-snes_fd installs PETSc's finite-difference Jacobian in SNESSetFromOptions; the SNES
    must not set the analytic one after it (a review found the sparse-matrix change did, so
    -snes_fd was silently ignored). Solved with -snes_fd, the analytic Jacobian is never
    called and the solve converges."""
    from petsc4py import PETSc
    from ngfpetsc import solver
    calls = []
    original = HeapFlowProblem.jacobian

    def counted(self, *args, **kw):
        calls.append(1)
        return original(self, *args, **kw)

    monkeypatch.setattr(HeapFlowProblem, "jacobian", counted)
    opts = PETSc.Options()
    opts.setValue("snes_fd", "1")
    try:
        sol = solver.solve(scene(W=4.0, H=5.0, spacing=0.5, solver={"preset": "lu"}),
                           verbose=False)
    finally:
        opts.delValue("snes_fd")
    assert sol.converged and not calls
    solver.solve(scene(W=4.0, H=5.0, spacing=0.5, solver={"preset": "lu"}), verbose=False)
    assert calls                                # (without the option it is the analytic one)


def _matrix_values(problem, X):
    J = problem.grid.da.createMatrix()
    problem.jacobian(None, X, J, J)
    return J


def difference(A, B) -> float:
    """The Frobenius norm of A - B."""
    from petsc4py import PETSc
    D = A.copy()
    D.axpy(-1.0, B)
    return D.norm(PETSc.NormType.FROBENIUS)


def ordered_term(reverse: dict):
    """The floor term and one more list of entries (v row, g column of each owned node),
    added in reverse order while ``reverse["on"]`` (on the ranks ``reverse["ranks"]``, default
    every rank): a term whose lists change with the state, same sizes and same sums."""
    from petsc4py import PETSc
    from ngfpetsc.grid import G
    rank = PETSc.COMM_WORLD.getRank()

    def term(p, coo=None):
        momentum.floor_no_slip(p, coo)
        if coo is not None:
            rows, cols = 2 * p.own + V, 2 * p.own + G
            vals = 1.0 + np.arange(rows.size, dtype=float)
            if reverse["on"] and rank in reverse.get("ranks", [rank]):
                rows, cols, vals = rows[::-1], cols[::-1], vals[::-1]
            coo.add(rows, cols, vals)
    return term


def test_a_refilled_jacobian_is_the_collected_one_and_a_changed_structure_is_rebuilt():
    """Later assemblies refill the first one's CSR structure and keep only a fingerprint of
    each list's indices. At another state (other wall nodes stick) the refilled matrix equals
    a fresh problem's collected one exactly; a term whose lists change with the state, here
    the same entries in reverse order (same sizes, same sums), is caught by the fingerprint and
    the structure rebuilt: with a size check alone its values would land in the wrong
    columns."""
    sc = scene(W=6.0, H=8.0, spacing=0.5)
    grid = scene_grid(sc, 8.0, 0.5, 0.5)
    reverse = {"on": False}
    term = ordered_term(reverse)

    refilled = HeapFlowProblem(sc, grid, replace_terms={"floor_no_slip": term})
    X = initial_guess(refilled)
    _matrix_values(refilled, X)                       # the first assembly: its structure
    first = refilled._patterns[False]
    Y = X.copy()
    Y.scale(1.02)                                     # another state
    fresh = HeapFlowProblem(sc, grid, replace_terms={"floor_no_slip": term})
    assert difference(_matrix_values(refilled, Y), _matrix_values(fresh, Y)) == 0.0
    assert refilled._patterns[False] is first         # refilled, not rebuilt
    reverse["on"] = True
    fresh = HeapFlowProblem(sc, grid, replace_terms={"floor_no_slip": term})
    assert difference(_matrix_values(refilled, Y), _matrix_values(fresh, Y)) == 0.0
    assert refilled._patterns[False] is not first     # the changed lists: a new structure


REBUILD_ON_ONE_RANK = """
import sys
from petsc4py import PETSc
sys.path.insert(0, sys.argv[1])
from conftest import scene
from ngfpetsc.guess import initial_guess
from ngfpetsc.problem import HeapFlowProblem
from ngfpetsc.solver import scene_grid
from test_problem import _matrix_values, difference, ordered_term

reverse = {"on": False, "ranks": [0]}
sc = scene(W=6.0, H=8.0, spacing=0.5)
grid = scene_grid(sc, 8.0, 0.5, 0.5)
refilled = HeapFlowProblem(sc, grid, replace_terms={"floor_no_slip": ordered_term(reverse)})
X = initial_guess(refilled)
_matrix_values(refilled, X)
reverse["on"] = True
A = _matrix_values(refilled, X)
fresh = HeapFlowProblem(sc, grid, replace_terms={"floor_no_slip": ordered_term(reverse)})
diff = difference(A, _matrix_values(fresh, X))
if PETSc.COMM_WORLD.getRank() == 0:
    print("difference", diff)
"""


def test_a_structure_rebuilt_on_one_rank_is_rebuilt_on_all(tmp_path):
    """The rebuild runs the terms again, and the patch's scatter is collective: a list that
    stops fitting on one rank only must make every rank rebuild (a review found that only
    that rank did, the others going on to the matrix assembly: a hang). Two ranks, the
    list reversed on rank 0 alone: the matrix equals a fresh problem's, within the time."""
    import shutil
    import subprocess
    import sys
    from conftest import ROOT, cli_env
    if shutil.which("mpiexec") is None:
        pytest.skip("mpiexec not available")
    script = tmp_path / "rebuild.py"
    script.write_text(REBUILD_ON_ONE_RANK)
    r = subprocess.run(["mpiexec", "-n", "2", sys.executable, str(script),
                        str(ROOT / "tests")], capture_output=True, text=True, env=cli_env(),
                       cwd=ROOT, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "difference 0.0" in r.stdout


def test_steady_and_time_step_jacobians_keep_a_structure_each():
    """The dynamic form's time steps (TS, with U') add the rate term's list, its steady rows
    (a SNES, no U') do not: a problem assembled both ways, alternately, keeps one structure
    of each kind and refills it, and each matrix equals a fresh problem's."""
    sc = scene(W=6.0, H=8.0, spacing=0.5, effects={"form": "dynamic"})
    grid = scene_grid(sc, 8.0, 0.5, 0.5)

    def matrices(problem, X, Xdot):
        steady, step = grid.da.createMatrix(), grid.da.createMatrix()
        problem.jacobian(None, X, steady, steady)
        problem.ijacobian(None, 0.0, X, Xdot, 10.0, step, step)
        return steady, step

    problem = HeapFlowProblem(sc, grid)
    X = initial_guess(problem)
    Xdot = X.copy()
    Xdot.scale(0.1)
    matrices(problem, X, Xdot)
    built = dict(problem._patterns)
    assert set(built) == {False, True}
    assert built[True].triplets > built[False].triplets     # the rate term's list
    again = matrices(problem, X, Xdot)
    assert all(problem._patterns[k] is built[k] for k in built)   # refilled, not rebuilt
    fresh = matrices(HeapFlowProblem(sc, grid), X, Xdot)
    assert difference(again[0], fresh[0]) == 0.0 and difference(again[1], fresh[1]) == 0.0
    assert difference(again[0], again[1]) > 0.0           # the rate term is in the step's


def test_the_sorted_structure_of_narrow_patches_is_the_boxed_one(monkeypatch):
    """A patch narrower than the stencil box takes the sort (``CSRPattern``'s fallback, np.unique):
    forced here by a box wider than the patch, it gives the same CSR structure and values as
    the boxed table."""
    from ngfpetsc import assembly
    sc = scene(W=6.0, H=8.0, spacing=0.5)
    grid = scene_grid(sc, 8.0, 0.5, 0.5)
    problem = HeapFlowProblem(sc, grid)
    X = initial_guess(problem)
    p, coo, boxed = problem.jacobian_triplets(X)
    monkeypatch.setattr(assembly.CSRPattern, "REACH", 10 * grid.ncols)
    p, coo, _ = HeapFlowProblem(sc, grid).jacobian_triplets(X)
    sorted_ = coo.structure
    assert np.array_equal(sorted_.indptr, boxed.indptr)
    assert np.array_equal(sorted_.indices, boxed.indices)
    assert np.array_equal(sorted_.position, boxed.position)
    assert np.array_equal(sorted_.values(coo, p.ell, p.g),
                          boxed.values(problem.jacobian_triplets(X)[1], p.ell, p.g))


def test_the_first_jacobian_reuses_the_assembly_that_found_the_pattern():
    """``pattern_matrix`` assembles the Jacobian once to find its structure; the SNES's first
    Jacobian at the same state takes that assembly instead of a second one (a whole
    assembly per stage: about 1.5 s at W = 142, 0.125 d on one rank), and it is the matrix a
    fresh problem assembles. At another state it assembles anew."""
    from petsc4py import PETSc
    sc = scene(W=6.0, H=8.0, spacing=0.5)
    grid = scene_grid(sc, 8.0, 0.5, 0.5)
    problem = HeapFlowProblem(sc, grid)
    X = initial_guess(problem)
    J = problem.pattern_matrix(X)
    calls = []
    evaluate = problem.evaluate
    problem.evaluate = lambda *a, **k: calls.append(k.get("jacobian")) or evaluate(*a, **k)
    problem.jacobian(None, X, J, J)
    assert True not in calls
    fresh = HeapFlowProblem(sc, grid)
    K = fresh.pattern_matrix(X)
    fresh.jacobian(None, X, K, K)
    K.axpy(-1.0, J)
    assert K.norm(PETSc.NormType.FROBENIUS) == 0.0
    Y = X.copy()
    Y.scale(1.0 + 1e-3)
    problem.jacobian(None, Y, J, J)
    assert True in calls


@pytest.mark.parametrize("name", ["lu", "mg"])
def test_mumps_orders_by_approximate_minimum_fill(name):
    """The lu preset (every small grid's direct solve) and the multigrid's coarsest level order
    MUMPS's factorisation by approximate minimum fill (ICNTL(7) = 2; MUMPS's automatic choice
    took longer, docs/solvers.md, "MUMPS's ordering"): INFOG(7) is the ordering MUMPS used."""
    from ngfpetsc.linesearch import MeritLineSearch
    from ngfpetsc.newton import _make_snes
    from ngfpetsc.options import OptionsScope, preset
    sc = scene(W=6.0, H=8.0, spacing=0.125, solver={"preset": name})
    grid = scene_grid(sc, 8.0, 0.125, 0.125)
    problem = HeapFlowProblem(sc, grid)
    X = initial_guess(problem)
    # (the preset itself, not the solver's choice, which factorises a grid this small: the
    # multigrid has one coarser level of at most COARSE_POINTS here)
    with OptionsScope(preset(name)):
        snes, _, J = _make_snes(problem, MeritLineSearch(problem), None, X)
        problem.jacobian(None, X, J, J)
        ksp = snes.getKSP()
        ksp.setOperators(J)
        ksp.setUp()
        pc = ksp.getPC()
        if name == "mg":        # the coarsest level's factorisation (multigrid.ReplicatedLU)
            pc = pc.getPythonContext().inner.getMGCoarseSolve().getPC().getPythonContext().lu
        assert pc.getFactorMatrix().getMumpsInfog(7) == 2


def test_the_sensitivity_solve_orders_mumps_like_the_presets():
    """The fit's sensitivity solve sets its MUMPS factorisation up itself (not from a preset):
    it takes the same ordering (presets.MUMPS_ORDERING)."""
    from ngfpetsc.presets import MUMPS_ORDERING
    from ngfpetsc.sensitivity import Sensitivity
    from ngfpetsc.solver import solve
    sc = scene(W=6.0, H=8.0, spacing=0.5)
    sol = solve(sc, verbose=False)
    s = Sensitivity(sol, lambda sc_, g=sol.grid: HeapFlowProblem(sc_, g))
    try:
        assert s.ksp.getPC().getFactorMatrix().getMumpsInfog(7) == MUMPS_ORDERING
    finally:
        s.destroy()
