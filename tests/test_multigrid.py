"""The geometric multigrid preset (``ngfpetsc.multigrid``).

* The hand-built point numbering is PETSc's DMDA ordering (checked against the DMDA's own
  application ordering, on 1 and 3 ranks).
* The interpolation is exact for functions bilinear in (x, z) - what linear interpolation
  between kept nodes must reproduce - on every level, for both fields alike.
* The multigrid preset, forced onto a grid small enough for the test (``-pc_gmg_direct_points
  0``), solves the same discrete equations as lu: Q*, v_max, v_wall agree to the convergence
  tolerance (asserted at 1e-7, as for the other presets), and Krylov iterations really ran.
* The coarsest level's factorisation (``multigrid.ReplicatedLU``) on 3 ranks: each rank holds
  a sequential MUMPS factor of the whole matrix, the solve is exact (to roundoff), also after
  a set-up on new values, and a second PC on the same matrix gives the same solution to the
  last bit.
* A Newton step that can end the solve (pointwise error e <= 3 sqrt(tol)) solves its linear
  system to min(ksp_rtol, 0.1 tol / e) (``newton.FinalStepTolerance``), and on W = 19,
  H = 20, 0.125 d that saves the finest stage a Newton step (measured: 5 -> 4).
"""
import math

import numpy as np
import pytest
from petsc4py import PETSc

from conftest import ROOT, key_numbers, petsc_options, read_summary, run_cli, scene, solved
from ngfpetsc.multigrid import Level, coarse_subset, hierarchy, interpolation_1d
from ngfpetsc.newton import FINAL_STEP_WINDOW, FinalStepTolerance


def test_coarse_subset_keeps_both_ends():
    for n in range(2, 40):
        keep = coarse_subset(n)
        assert keep[0] == 0 and keep[-1] == n - 1
        assert np.all(np.diff(keep) >= 1) and np.all(np.diff(keep) <= 2)


def test_linear_interpolation_is_exact_for_linear_functions():
    for n in (5, 6, 17, 140):
        for x in (np.arange(float(n)), np.cumsum(np.linspace(1.0, 2.0, n))):   # uneven too
            keep = coarse_subset(n)
            left, right, w = interpolation_1d(x, keep)
            f = 3.0 - 0.25 * x[keep]
            assert np.allclose((1 - w) * f[left] + w * f[right], 3.0 - 0.25 * x)


NUMBERING_CHECK = """
import numpy as np
from petsc4py import PETSc
from ngfpetsc.multigrid import dmda_numbering
ok = True
for sizes in [(37, 23), (72, 140), (5, 9)]:
    da = PETSc.DMDA().create(dim=2, dof=2, sizes=sizes, stencil_width=2, comm=PETSc.COMM_WORLD)
    lx, ly = da.getOwnershipRanges()[:2]
    n = sizes[0] * sizes[1]
    petsc = da.getAO().app2petsc(2 * np.arange(n, dtype=PETSc.IntType)) // 2
    ok &= bool(np.array_equal(petsc.reshape(sizes[1], sizes[0]), dmda_numbering(lx, ly)))
    da.destroy()
ok = PETSc.COMM_WORLD.tompi4py().allreduce(ok, op=__import__("mpi4py.MPI").MPI.LAND)
PETSc.Sys.Print("numbering", "ok" if ok else "WRONG")
"""


@pytest.mark.parametrize("ranks", [1, 3])
def test_numbering_is_the_dmda_ordering(ranks, tmp_path):
    script = tmp_path / "check.py"
    script.write_text(NUMBERING_CHECK)
    import shutil
    import subprocess
    import sys
    from conftest import cli_env
    cmd = [sys.executable, str(script)]
    if ranks > 1:
        mpiexec = shutil.which("mpiexec")
        if mpiexec is None:
            pytest.skip("mpiexec not available")
        cmd = [mpiexec, "-n", str(ranks)] + cmd
    r = subprocess.run(cmd, capture_output=True, text=True, env=cli_env(), timeout=120)
    assert r.returncode == 0, r.stderr
    assert "numbering ok" in r.stdout


def test_interpolation_reproduces_bilinear_fields():
    """P applied to the coarse samples of a + b i + c j + e i j (per field) gives the fine
    samples exactly, on every level (one rank)."""
    da = PETSc.DMDA().create(dim=2, dof=2, sizes=(23, 30), stencil_width=2, comm=PETSc.COMM_SELF)
    mats = hierarchy(da, coarse_points=20)
    assert len(mats) >= 3
    level = Level(*[np.asarray(s) for s in da.getOwnershipRanges()[:2]], 0, 0)
    fine_levels = [level]
    for _ in mats:
        level = level.coarsen()[0]
        fine_levels.append(level)
    # coordinates (fine-grid node indices) of each level's nodes
    xs, zs = [np.arange(23.0)], [np.arange(30.0)]
    for _ in mats:
        xs.append(xs[-1][coarse_subset(len(xs[-1]))])
        zs.append(zs[-1][coarse_subset(len(zs[-1]))])

    def sample(x, z):
        X, Z = np.meshgrid(x, z)
        f = np.stack([1.0 + 0.3 * X - 0.2 * Z + 0.01 * X * Z, -2.0 + X * Z], axis=-1)
        return f.ravel()

    for k, P in enumerate(mats[::-1]):          # finest interpolation first
        c, f = P.createVecRight(), P.createVecLeft()
        c.getArray()[:] = sample(xs[k + 1], zs[k + 1])
        P.mult(c, f)
        assert np.allclose(f.getArray(), sample(xs[k], zs[k]), rtol=0, atol=1e-12)
    da.destroy()


MG = {"preset": "mg", "options": {"pc_gmg_direct_points": 0, "pc_gmg_coarse_points": 40}}


def test_multigrid_preset_matches_lu():
    ref, ur = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=28.0, solver={"preset": "lu"}))
    sol, u = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=28.0, solver=MG))
    got, want = key_numbers(sol, u), key_numbers(ref, ur)
    for k, r in want.items():
        assert math.isclose(got[k], r, rel_tol=1e-7), (k, got[k], r)
    assert sol.ksp_its > 2 * sol.snes_its         # a Krylov method really ran
    assert np.all(u[:, 0, 0] >= 0.0)              # the wall bound holds exactly


def test_multigrid_preset_on_two_ranks(small_scene, tmp_path):
    out = {}
    for name, (ranks, args) in {"lu1": (1, ["--set", "solver.preset=lu"]),
                                "mg2": (2, ["--set", "solver.preset=mg",
                                            "-pc_gmg_direct_points", "0",
                                            "-pc_gmg_coarse_points", "40"])}.items():
        r = run_cli(["run", str(small_scene), "--out", str(tmp_path / name), "--no-plot",
                     "-ngf_quiet", *args], ranks=ranks)
        assert r.returncode == 0, r.stderr
        out[name] = read_summary(tmp_path / name)
    assert out["mg2"]["solver"]["ksp_its_total"] > 2 * out["mg2"]["solver"]["snes_its_total"]
    for k in ("Q_star", "v_max", "h_flow"):
        assert math.isclose(out["mg2"][k], out["lu1"][k], rel_tol=1e-7), k


def test_the_grid_sequences_bilinear_interpolation_is_scipys():
    """``sequencing.bilinear`` (the start of a refined stage) against scipy's
    RegularGridInterpolator, an independent bilinear interpolant, on the extended cell-centred
    z nodes (surface and floor added) and the vertex-centred x nodes of a 1 d grid, at the
    nodes of the 0.5 d grid (every fine node inside the coarse range, the end nodes included)."""
    from scipy.interpolate import RegularGridInterpolator
    from ngfpetsc.sequencing import bilinear
    rng = np.random.default_rng(7)
    zc = np.concatenate([[0.0], np.arange(0.5, 20.0, 1.0), [20.0]])
    xc = np.arange(0.0, 10.0)
    values = rng.normal(size=(zc.size, xc.size))
    zf, xf = np.arange(0.25, 20.0, 0.5), np.arange(0.0, 9.01, 0.5)
    Z, X = np.meshgrid(zf, xf, indexing="ij")
    reference = RegularGridInterpolator((zc, xc), values)(
        np.column_stack([Z.ravel(), X.ravel()])).reshape(Z.shape)
    assert np.allclose(bilinear(zc, xc, values, zf, xf), reference, rtol=0, atol=1e-14)


def _snes(ksp_type="gmres", ew=False):
    snes = PETSc.SNES().create(comm=PETSc.COMM_SELF)
    snes.getKSP().setType(ksp_type)
    snes.getKSP().setTolerances(rtol=1e-4, atol=1e-50, max_it=500)
    snes.setUseEW(ew)
    return snes


def test_a_step_that_can_end_the_solve_gets_a_tighter_krylov_tolerance():
    tol, safety = 1e-9, 0.1
    edge = FINAL_STEP_WINDOW * math.sqrt(tol)        # the window's edge
    snes = _snes()
    rule = FinalStepTolerance(snes, tol=tol, safety=safety)
    rtol = lambda: snes.getKSP().getTolerances()[0]      # noqa: E731
    others = snes.getKSP().getTolerances()[1:]           # atol, divtol, max_it
    rule.update(snes, 1e-2)             # far: the preset's tolerance
    assert rtol() == 1e-4
    rule.update(snes, 0.5 * edge)       # inside the window
    assert math.isclose(rtol(), safety * tol / (0.5 * edge))
    assert snes.getKSP().getTolerances()[1:] == others and others[2] == 500    # kept
    rule.update(snes, 1.05 * edge)      # just outside: back to the preset's
    assert rtol() == 1e-4
    rule.update(snes, 1e-3 * safety * tol / 1e-4)   # safety tol / e above 1e-4: the preset's
    assert rtol() == 1e-4
    for other, safety in ((snes, 0.0), (_snes("preonly"), 0.1), (_snes(ew=True), 0.1)):
        FinalStepTolerance(other, 1e-9, safety).update(other, 1e-5)
        assert other.getKSP().getTolerances()[0] == 1e-4
        other.destroy()


def test_the_final_step_tolerance_saves_the_finest_stage_a_newton_step():
    from ngfpetsc.scene import load_scene
    from ngfpetsc.solver import solve
    sc = load_scene(ROOT / "runs" / "paper" / "fig2_theta28.0.toml", ["geometry.spacing=0.125"])
    finest = {}
    for safety in ("0.1", "0"):
        with petsc_options({"ngf_final_step_safety": safety}):
            sol = solve(sc, verbose=False)
        assert sol.converged, sol.reason
        finest[safety] = sol.levels[-1]["snes_its"]
    assert finest["0.1"] < finest["0"], finest


REPLICATED_CHECK = """
import numpy as np
from petsc4py import PETSc
from ngfpetsc.multigrid import ReplicatedLU
n = 300
A = PETSc.Mat().createAIJ(size=(n, n), nnz=(3, 2), comm=PETSc.COMM_WORLD)
lo, hi = A.getOwnershipRange()
for i in range(lo, hi):      # a nonsymmetric tridiagonal matrix, diagonally dominant
    A.setValue(i, i, 4.0 + i / n)
    if i > 0:
        A.setValue(i, i - 1, -1.0 - 0.5 * (i % 3))
    if i < n - 1:
        A.setValue(i, i + 1, -1.5)
A.assemble()
opts = PETSc.Options()
opts.setValue("t_replicated_pc_type", "lu")
opts.setValue("t_replicated_pc_factor_mat_solver_type", "mumps")
pc = PETSc.PC().create(comm=PETSc.COMM_WORLD)
pc.setOptionsPrefix("t_")
pc.setType(PETSc.PC.Type.PYTHON)
ctx = ReplicatedLU()
pc.setPythonContext(ctx)
pc.setOperators(A, A)
pc.setUp()
x_true = A.createVecRight()
x_true.setArray(np.sin(np.arange(lo, hi)))
b = A.createVecLeft()
A.mult(x_true, b)
x = A.createVecRight()
pc.apply(b, x)
x.axpy(-1.0, x_true)
err = x.norm(PETSc.NormType.INFINITY)
first = x.getArray().copy()
A.scale(2.0)                 # new values on the same pattern (a later Newton step)
pc.setUp()
x2 = A.createVecRight()
pc.apply(b, x2)              # the refactorised solve: x_true / 2
x2.axpy(-0.5, x_true)
err = max(err, x2.norm(PETSc.NormType.INFINITY))
A.scale(0.5)                 # a fresh PC on the first values: the same solution to the last bit
pc2 = PETSc.PC().create(comm=PETSc.COMM_WORLD)
pc2.setOptionsPrefix("t_")
pc2.setType(PETSc.PC.Type.PYTHON)
pc2.setPythonContext(ReplicatedLU())
pc2.setOperators(A, A)
pc2.setUp()
x3 = A.createVecRight()
pc2.apply(b, x3)
x3.axpy(-1.0, x_true)
same = bool(np.array_equal(x3.getArray(), first))
comm = PETSc.COMM_WORLD.tompi4py()
sequential = ctx.lu.getFactorMatrix().getComm().getSize() == 1 and \
    ctx.lu.getFactorSolverType() == "mumps" and ctx.lu.getOperators()[0].getSize() == (n, n)
# every rank's copy solves the whole system alike: the gathered right-hand side's solution
whole = ctx.x.getArray() if ctx.x is not None else None
same = same and (whole is None or len({w.tobytes() for w in comm.allgather(whole)}) == 1)
ok = comm.allreduce(err < 1e-12 and same and sequential, op=__import__("mpi4py.MPI").MPI.LAND)
PETSc.Sys.Print("replicated", "ok" if ok else f"WRONG {err} {same} {sequential}")
for obj in (pc, pc2, A, b, x, x2, x3, x_true):   # before PETSc's finalisation, as the solver does
    obj.destroy()
"""


def test_the_coarsest_factorisation_is_whole_on_every_rank(tmp_path):
    import shutil
    import subprocess
    import sys
    from conftest import cli_env
    script = tmp_path / "check.py"
    script.write_text(REPLICATED_CHECK)
    mpiexec = shutil.which("mpiexec")
    if mpiexec is None:
        pytest.skip("mpiexec not available")
    r = subprocess.run([mpiexec, "-n", "3", sys.executable, str(script)], capture_output=True,
                       text=True, env=cli_env(), timeout=120)
    assert r.returncode == 0, r.stderr
    assert "replicated ok" in r.stdout, r.stdout


class _SpikyPC:
    """A Python PC M^-1 = diag(1, ..., 1, spike), and the attributes ``ScaledResidualCheck``
    reads of a ``GalerkinMG`` (its row scaling ``d``, ``direct``)."""

    def __init__(self, n, spike):
        self.direct = False
        self.d = PETSc.Vec().createSeq(n)
        self.d.set(1.0)
        self.diag = np.append(np.ones(n - 1), spike)

    def apply(self, pc, x, y):
        y.getArray()[:] = self.diag * x.getArray(readonly=True)


def _spiky_solve(check: bool, spike: float = 1e8, diagonal=None):
    """(||b - A x|| / ||b||, iterations, x) after left-preconditioned GMRES to 1e-4 on
    A = I (or ``diag(diagonal)``), b = 1."""
    from ngfpetsc.multigrid import ScaledResidualCheck
    n = 10
    A = PETSc.Mat().createAIJ((n, n), nnz=1, comm=PETSc.COMM_SELF)
    for i in range(n):
        A.setValue(i, i, 1.0 if diagonal is None else diagonal[i])
    A.assemble()
    ksp = PETSc.KSP().create(PETSc.COMM_SELF)
    ksp.setOperators(A)
    ksp.setType("gmres")
    ksp.setTolerances(rtol=1e-4)
    pc = ksp.getPC()
    pc.setType("python")
    pc.setPythonContext(_SpikyPC(n, spike))
    if check:
        ksp.setConvergenceTest(ScaledResidualCheck(0.5))
    b, x = A.createVecs()
    b.set(1.0)
    ksp.solve(b, x)
    r = b.duplicate()
    A.mult(x, r)
    r.aypx(-1.0, b)
    return r.norm() / b.norm(), ksp.getIterationNumber(), x.getArray().copy()


def test_the_krylov_stop_is_checked_on_the_true_scaled_residual():
    # M^-1 b is one spike: one GMRES iteration removes it and the preconditioned norm falls by
    # 3e-8, while 9 of the 10 residual entries have not moved (PETSc's own test stops there);
    # ScaledResidualCheck sees the row-scaled true residual at 0.95 of its start and goes on
    # to the exact solution (two distinct eigenvalues: two iterations)
    assert _spiky_solve(check=False)[0] > 0.9
    assert _spiky_solve(check=True)[0] < 1e-8


def test_the_residual_check_stops_where_petsc_does_when_the_norms_agree():
    # no spike (M^-1 = I, A = diag of ten values from 1 to 1 / 3: several iterations): PETSc's
    # default test and the check stop at the same iteration with the same iterate
    diagonal = 1.0 / np.linspace(1.0, 3.0, 10)
    plain = _spiky_solve(check=False, spike=1.0, diagonal=diagonal)
    checked = _spiky_solve(check=True, spike=1.0, diagonal=diagonal)
    assert plain[1] == checked[1] > 1
    assert np.array_equal(plain[2], checked[2])


def test_the_residual_check_is_installed_on_the_multigrid_preset_when_asked():
    from ngfpetsc.multigrid import ScaledResidualCheck, install_residual_check

    def ksp_with(pc_type, options=None):
        ksp = PETSc.KSP().create(PETSc.COMM_SELF)
        pc = ksp.getPC()
        with petsc_options(options or {}):
            if pc_type == "gmg":
                pc.setType("python")
                pc.setPythonType("ngfpetsc.multigrid.GalerkinMG")
            else:
                pc.setType(pc_type)
            ksp.setFromOptions()
            return install_residual_check(ksp)

    on = {"pc_gmg_residual_check": "0.5"}
    assert isinstance(ksp_with("gmg", on), ScaledResidualCheck)
    assert ksp_with("gmg") is None                                  # off by default
    assert ksp_with("gmg", dict(on, ksp_convergence_test="skip")) is None
    assert ksp_with("gmg", dict(on, ksp_pc_side="right")) is None
    assert ksp_with("ilu", on) is None
