"""Derivatives of a converged solution's observables with respect to scene parameters.

At a solution X(p) of R(X, p) = 0 (the scene's own residual, ``HeapFlowProblem``) the
derivative of a functional m(X) with respect to a parameter p is

    dm/dp = dm/dX dX/dp,     J dX/dp = -dR/dp,     J = dR/dX (the exact Jacobian),

computed in one of two ways:

* **adjoint**: one transposed solve ``J^T lambda = (dm/dX)^T`` and then
  ``dm/dp_k = -lambda^T dR/dp_k`` for every parameter k: one solve whatever the number of
  parameters (:meth:`Sensitivity.adjoint_gradient`);
* **tangent**: ``dX/dp_k = -J^{-1} dR/dp_k``, one solve per parameter, which gives the
  derivative of every observable at once (the Jacobian of the residuals that Gauss-Newton
  and the covariance need, :meth:`Sensitivity.tangent`).

``dR/dp_k`` is a central difference of the residual in p_k alone at fixed X (the residual
is linear in mu_w and smooth in the material parameters; no solve). The wall complementarity
of friction walls (rows ``min(c ell, R)``) is differentiated with its active set frozen at the
solution: sticking nodes stay stuck, slipping ones slip (a node exactly at the switch, v = 0
and R = 0, has one-sided derivatives; the frozen set picks the side the solution took).

The linear solves factorise J once with MUMPS (``-sensitivity_`` options prefix, e.g.
``-sensitivity_pc_factor_mat_solver_type superlu_dist``) and reuse the factors for every
right-hand side and for the transposed solve.
"""
from __future__ import annotations

import numpy as np
from petsc4py import PETSc

from .observables import Observables
from .presets import MUMPS_ORDERING
from .scene import Scene, value_range
from .solution import Solution

FD_STEP = 1e-6
"""Relative step of the central difference of the residual in a parameter."""


def parameter_value(scene: Scene, key: str) -> float:
    section, name = key.split(".")
    return float(scene.data[section][name])


class Sensitivity:
    """Derivatives at a converged solution ``sol`` (collective over the solve's ranks).

    ``problem_for(scene)`` builds the residual of a scene on ``sol.grid`` the way the solver
    did (``Strategy.problem``)."""

    def __init__(self, sol: Solution, problem_for):
        self.sol, self.grid, self.X = sol, sol.grid, sol.X
        self.problem_for = problem_for
        J = self.grid.da.createMatrix()
        sol.problem.jacobian(None, self.X, J, J)
        self.J = J
        ksp = PETSc.KSP().create(comm=self.grid.da.getComm())
        ksp.setOptionsPrefix("sensitivity_")
        ksp.setOperators(J)
        ksp.setType("preonly")
        pc = ksp.getPC()
        pc.setType("lu")
        pc.setFactorSolverType("mumps")
        ksp.setFromOptions()
        if pc.getType() == PETSc.PC.Type.LU and pc.getFactorSolverType() == "mumps":
            pc.setFactorSetUpSolverType()        # (-sensitivity_mat_mumps_icntl_7 still wins)
            pc.getFactorMatrix().setMumpsIcntl(7, MUMPS_ORDERING)
        ksp.setUp()
        self.ksp = ksp
        self._dR: dict[str, PETSc.Vec] = {}

    def residual_derivative(self, key: str) -> PETSc.Vec:
        """dR/dp at fixed X for the scene key ``key`` (central difference, one-sided at the
        key's lower limit)."""
        if key in self._dR:
            return self._dR[key]
        scene = self.sol.scene
        p = parameter_value(scene, key)
        h = FD_STEP * max(abs(p), 1e-2)
        lo = p - h if p - h >= value_range(key)[0] else p
        hi = p + h
        out = []
        for value in (hi, lo):
            F = self.X.duplicate()
            self.problem_for(scene.replace(**{key: value})).residual(None, self.X, F)
            out.append(F)
        out[0].axpy(-1.0, out[1])
        out[0].scale(1.0 / (hi - lo))
        out[1].destroy()
        self._dR[key] = out[0]
        return out[0]

    def adjoint_gradient(self, observables: Observables, weights: np.ndarray,
                         keys: list[str]) -> np.ndarray:
        """d/dp_k of sum_i weights_i pred_i for every key (one transposed solve)."""
        rhs = observables.state_gradient(self.X, weights)
        lam = self.X.duplicate()
        self.ksp.solveTranspose(rhs, lam)
        grad = np.array([-lam.dot(self.residual_derivative(k)) for k in keys])
        rhs.destroy()
        lam.destroy()
        return grad

    def tangent(self, observables: Observables, keys: list[str]) -> np.ndarray:
        """d pred_i / d p_k, shape (observations, keys) (one solve per key)."""
        cols = []
        dX = self.X.duplicate()
        for k in keys:
            self.ksp.solve(self.residual_derivative(k), dX)
            dX.scale(-1.0)
            cols.append(observables.directional(self.X, dX))
        dX.destroy()
        return np.column_stack(cols)

    def destroy(self):
        for obj in [self.ksp, self.J, *self._dR.values()]:
            obj.destroy()
        self._dR = {}
