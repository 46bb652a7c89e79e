"""Field-split presets (AMG on v, pyamg on g) give the solution of the direct solve.

Friction walls with a field-split preset use the semismooth complementarity rows (on the half
width); the reference is lu with SNESVI on the full width, an independent treatment of the
same equations. Both stop at pointwise residual 1e-9, so Q*, v_max and v_wall agree to ~1e-9;
asserted at the issue's 1e-7.
"""
import math

import pytest

from conftest import key_numbers, read_summary, run_cli, scene, solved

PRESETS = ["fieldsplit_hypre", "fieldsplit_gamg", "fieldsplit_hypre_telescope"]


@pytest.fixture(scope="module")
def reference():
    sol, u = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=28.0,
                          solver={"complementarity": "vi"}, geometry={"symmetry": "none"}))
    assert sol.problem.uses_vi
    return key_numbers(sol, u)


@pytest.mark.parametrize("preset", PRESETS)
def test_fieldsplit_preset_matches_lu(preset, reference):
    sol, u = solved(scene(W=6.0, H=8.0, spacing=0.25, theta=28.0, solver={"preset": preset}))
    assert not sol.problem.uses_vi            # semismooth rows under the field split
    got = key_numbers(sol, u)
    for k, ref in reference.items():
        assert math.isclose(got[k], ref, rel_tol=1e-7), (k, got[k], ref)
    assert sol.ksp_its > sol.snes_its         # a Krylov method really ran


@pytest.mark.parametrize("preset", PRESETS)
def test_fieldsplit_preset_on_two_ranks(preset, small_scene, tmp_path):
    out = {}
    for name, (ranks, p) in {"lu1": (1, "lu"), "fs2": (2, preset)}.items():
        r = run_cli(["run", str(small_scene), "--out", str(tmp_path / name), "--no-plot",
                     "--set", f"solver.preset={p}", "-ngf_quiet"], ranks=ranks)
        assert r.returncode == 0, r.stderr
        out[name] = read_summary(tmp_path / name)
    assert out["fs2"]["solver"]["n_ranks"] == 2
    for k in ("Q_star", "v_max", "h_flow"):
        assert math.isclose(out["fs2"][k], out["lu1"][k], rel_tol=1e-7), k


def test_fieldsplit_krylov_limit_does_not_end_newton():
    """A Krylov solve stopped by its iteration limit gives its step: with 8 FGMRES iterations
    (W = 19, 0.5 d needs 8 to 27 for 1e-10), PETSc's default of one linear-solve failure per
    SNES run failed every phase and the solve; with the preset's the cold PTC and the Newton
    stage converge, in at most two Newton steps more than the unlimited solve's 14."""
    from ngfpetsc.options import preset
    assert preset("fieldsplit_hypre")["snes_max_linear_solve_fail"] > 100
    sc = scene(W=19.0, H=20.0, spacing=0.5, theta=28.0,
               solver={"preset": "fieldsplit_hypre", "options": {"ksp_max_it": 8}})
    sol, _ = solved(sc)
    phases = [ph["phase"] for level in sol.levels for ph in level["phases"]]
    assert phases == ["ptc", "newton"], phases        # no fallback
    per_step = [k for level in sol.levels for k in level["ksp_per_step"]]
    assert max(per_step) == 8 and per_step.count(8) >= 3, per_step     # the limit was hit
    assert sol.snes_its_total <= 14 + 2
