"""Named PETSc option sets (solver presets), as plain data.

Selected by ``solver.preset`` in a scene; every entry can be overridden by ``solver.options`` or
on the command line. Kept PETSc-free so that scenes are validated before PETSc starts.
"""

PRESETS: dict[str, dict] = {
    # Direct solve (reference): MUMPS works on one rank and under mpiexec alike.
    "lu": {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_solver_type": "mumps"},
    # PETSc's own sparse LU (one rank only).
    "lu_petsc": {"ksp_type": "preonly", "pc_type": "lu", "pc_factor_mat_ordering_type": "nd"},
}

_FIELDSPLIT = {
    "ksp_type": "fgmres", "ksp_gmres_restart": 200, "ksp_rtol": 1e-10, "ksp_atol": 1e-50,
    "ksp_max_it": 1000,
    # Schur complement, full factorisation, S ~ A_gg - A_gv diag(A_vv)^-1 A_vg ("selfp"): the
    # only split whose AMG version converged on W = 142, H = 140 (70 FGMRES iterations where
    # additive and multiplicative hit 300 without converging; W = 19: 24 against 20 for
    # multiplicative). Measured by runs/bench/split_study.py; see docs/solvers.md.
    "pc_type": "fieldsplit", "pc_fieldsplit_type": "schur",
    "pc_fieldsplit_schur_fact_type": "full", "pc_fieldsplit_schur_precondition": "selfp",
    "fieldsplit_v_ksp_type": "preonly",
    "fieldsplit_g_ksp_type": "preonly", "fieldsplit_g_pc_type": "python",
    "fieldsplit_g_pc_python_type": "ngfpetsc.amg.PyAMGPC",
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
