"""ngfpetsc: steady non-local granular fluidity (NGF) heap flows on PETSc.

Modules, one job each (docs/architecture.md has the layers and where to change what):

* ``rheology``      pointwise constitutive laws and the pressure P (numpy only)
* ``wall_laws``     the registry of side-wall kinds (what each is apart from its terms)
* ``quantities``    reported numbers from arrays (Q*, v_max, h, lambda, wall stick/slip)
* ``parallel``      the collective reductions every module uses; independent chains over MPI
* ``scene``, ``presets``   scene files (schema, validation, overrides) and option sets as data
* ``grid``          the DMDA (fields v, g; stored unknowns ell, ln g) and the finite-volume geometry
* ``assembly``      vectorised residual/Jacobian building blocks on a ghosted patch
* ``momentum``, ``fluidity``, ``wall_friction``   one module per physics term (the wall laws,
                    constant and rate-dependent friction, in ``wall_friction``)
* ``problem``       the terms a scene switches on, and the SNES callbacks
* ``mms``           manufactured solutions (verification, steady and dynamic forms)
* ``options``, ``config``   PETSc option layering; the ``-ngf_*`` table read into a SolverConfig
* ``multigrid``, ``amg``   geometric multigrid on the coupled Jacobian (preset ``mg``); pyamg
                    as a PC
* ``solution``, ``guess``, ``linesearch``, ``pseudo_transient``, ``newton``, ``strategy``
                    one solve: the record, the start, the step length, PTC, one SNES run,
                    globalisation and fallbacks
* ``column``, ``sequencing``, ``restart``, ``solver``   the plan of a solve: the x-invariant
                    column, grid levels, a start from a saved run, ``solve``
* ``dynamic``       the dynamic form under PETSc TS
* ``flow_control``, ``sweep``, ``error_estimate``   flow-rate control, sweeps, grid-error bars
* ``fit``, ``fit_data``, ``observables``, ``sensitivity``, ``fit_output``, ``fit_cli``
                    calibration (``ngfpetsc fit``): the misfit and TAO, the measurements, the
                    observables as functionals of v, adjoint and tangent derivatives, fit.json
                    and fit.png, the command
* ``output``, ``plotting``, ``provenance``   files, figures, the code's identity
* ``studies``       a command-line run in a fresh directory, read back: the runs/ scripts' runner
* ``interrupt``, ``sizing``, ``cli``   Ctrl-C, the pre-flight memory estimate, the command line
"""
import os as _os

# One thread per MPI rank unless the user says otherwise: with as many ranks as cores, the
# OpenMP threads of hypre and the OpenBLAS threads of numpy only compete (measured: the
# fieldsplit_hypre preset on one rank took 3.2 s with the default threads, 1.8 s with one).
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    _os.environ.setdefault(_var, "1")

__version__ = "0.1.0"
