"""Named PETSc option sets (solver presets), as plain data.

Selected by ``solver.preset`` in a scene; every entry can be overridden by ``solver.options`` or
on the command line. Kept PETSc-free so that scenes are validated before PETSc starts.
"""

MUMPS_ORDERING = 2
"""MUMPS's ICNTL(7) for its factorisations (the lu preset, the multigrid's coarsest level, the
sensitivity solve): the approximate minimum fill, instead of MUMPS's automatic choice (PORD
with Debian's build), which costs more than it saves on these 2-field grid matrices
(docs/solvers.md, "MUMPS's ordering")."""

PRESETS: dict[str, dict] = {
    # Direct solve (reference): MUMPS works on one rank and under mpiexec alike.
    "lu": {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps",
           "mat_mumps_icntl_7": MUMPS_ORDERING},
    # PETSc's own sparse LU (one rank only).
    "lu_petsc": {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_ordering_type": "nd"},
    # Geometric multigrid on the coupled Jacobian (ngfpetsc.multigrid): Galerkin coarse
    # operators, ILU(0) smoothing on the interleaved (v, g) points, row scaling.
    # Grids of at most 5000 points are factorised instead (-pc_gmg_direct_points). Inexact
    # Newton: GMRES to 1e-4 of the preconditioned residual, which is row-scaled (left
    # preconditioning): W = 142, H = 140, 0.5 d took the same 11 Newton steps as with 1e-8
    # and half the Krylov iterations; 1e-2 and Eisenstat-Walker took 90 Newton steps.
    "mg": {"ksp_type": "gmres", "ksp_gmres_restart": 100, "ksp_rtol": 1e-4, "ksp_atol": 1e-50,
           "ksp_max_it": 500, "pc_type": "python",
           "pc_python_type": "ngfpetsc.multigrid.GalerkinMG"},
}

_FIELDSPLIT = {
    "ksp_type": "fgmres", "ksp_gmres_restart": 200, "ksp_rtol": 1e-10, "ksp_atol": 1e-50,
    "ksp_max_it": 1000,
    # Schur complement, full factorisation, S ~ A_gg - A_gv diag(A_vv)^-1 A_vg ("selfp"): the
    # only split whose AMG version converged on W = 142, H = 140 (73 FGMRES iterations where
    # additive and multiplicative hit 300 without converging; W = 19: 22 against 19 for
    # multiplicative). Measured by runs/bench/split_study.py; see docs/solvers.md.
    "pc_type": "fieldsplit", "pc_fieldsplit_type": "schur",
    "pc_fieldsplit_schur_fact_type": "full", "pc_fieldsplit_schur_precondition": "selfp",
    "fieldsplit_v_ksp_type": "preonly",
    "fieldsplit_g_ksp_type": "preonly", "fieldsplit_g_pc_type": "python",
    "fieldsplit_g_pc_python_type": "ngfpetsc.amg.PyAMGPC",
    # A Krylov solve stopped short of 1e-10 (at ksp_max_it, or by a breakdown or a failed
    # preconditioner: PETSc counts every failure but a NaN, which still ends the phase) still
    # gives the Newton step its iterate (FGMRES minimises ||J y - F||, so y descends on ||F||^2
    # unless the solve failed outright), and the merit search and the domain check judge that
    # step: the iteration limit bounds the work of one step and never ends the phase. PETSc's
    # default (1 failure) did: W = 142, H = 140, 1 d on one rank, whose second-order stage's
    # first solve needs 240 to more than 1000 iterations from build to build, then fell back
    # to PTC (16 steps, 46.7 s against 5 steps and 28.4 s in a run below the limit); with a
    # limit of 8, W = 19, 0.5 d takes 15 Newton steps against 14 (docs/solvers.md).
    "snes_max_linear_solve_fail": 1000000,
}
# Field split on (v, g): AMG on the velocity block, pyamg on the fluidity block. Friction walls
# then use the semismooth complementarity rows (SNESVI's reduced space breaks the split).
PRESETS["fieldsplit_hypre"] = dict(_FIELDSPLIT, fieldsplit_v_pc_type="hypre",
                                   fieldsplit_v_pc_hypre_type="boomeramg")
PRESETS["fieldsplit_gamg"] = dict(_FIELDSPLIT, fieldsplit_v_pc_type="gamg")
# The same as fieldsplit_hypre, but the g block (the Schur complement's preconditioning matrix)
# is gathered onto one rank by PCTELESCOPE and pyamg runs on the whole of it, instead of on each
# rank's diagonal block (block Jacobi, the default of ngfpetsc.amg.PyAMGPC). On one rank the two
# are the same method.
PRESETS["fieldsplit_hypre_telescope"] = dict(
    PRESETS["fieldsplit_hypre"], fieldsplit_g_pc_type="telescope",
    fieldsplit_g_pc_telescope_reduction_factor=1,   # set to the rank count by the solver
    fieldsplit_g_telescope_ksp_type="preonly", fieldsplit_g_telescope_pc_type="python",
    fieldsplit_g_telescope_pc_python_type="ngfpetsc.amg.PyAMGPC")
del PRESETS["fieldsplit_hypre_telescope"]["fieldsplit_g_pc_python_type"]


def is_fieldsplit(name: str) -> bool:
    return name.startswith("fieldsplit")


def reduced_space_ok(name: str) -> bool:
    """Whether the preset's preconditioner works on SNESVI's reduced-space matrices (LU does;
    the geometric multigrid is built on the whole grid)."""
    return PRESETS[name].get("pc_python_type") != "ngfpetsc.multigrid.GalerkinMG"
