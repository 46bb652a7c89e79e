"""ngfpetsc: steady non-local granular fluidity (NGF) heap flows on PETSc.

Modules, one job each:

* ``rheology``      pointwise constitutive laws (numpy only)
* ``scene``         scene files: schema, validation, overrides
* ``grid``          the DMDA (fields v, g) and the geometry of the finite volumes
* ``assembly``      vectorised residual/Jacobian building blocks on a ghosted patch
* ``momentum``, ``fluidity``, ``wall_friction``   one module per physics term
* ``problem``       the terms a scene switches on, and the SNES callbacks
* ``column``        the x-invariant column (initial guess, frictionless limit)
* ``solver``        SNES / SNESVI, convergence test, continuation
* ``quantities``, ``output``, ``plotting``   reported numbers and files
* ``mms``           manufactured solutions (verification)
* ``pseudo_transient``  the SER controller of the pseudo-transient globalisation
* ``dynamic``       the dynamic form under PETSc TS
* ``flow_control``, ``sweep``   flow-rate control and parameter sweeps
* ``amg``           pyamg as a PETSc Python preconditioner
* ``multigrid``     geometric multigrid on the coupled Jacobian (the default preset ``mg``)
* ``interrupt``     Ctrl-C that stops a run at the next Newton iteration or time step
* ``sizing``        the pre-flight estimate of unknowns and memory
* ``fit``, ``fit_data``, ``observables``, ``sensitivity``, ``fit_output``, ``fit_cli``
                    calibration (``ngfpetsc fit``): the misfit and TAO, the measurements, the
                    observables as functionals of v, adjoint and tangent derivatives, fit.json
                    and fit.png, the command
"""
import os as _os

# One thread per MPI rank unless the user says otherwise: with as many ranks as cores, the
# OpenMP threads of hypre and the OpenBLAS threads of numpy only compete (measured: the
# fieldsplit_hypre preset on one rank took 3.2 s with the default threads, 1.8 s with one).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
