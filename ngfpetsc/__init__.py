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
"""
__version__ = "0.1.0"
