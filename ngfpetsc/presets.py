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
