"""Momentum balance for the downslope velocity v (antiplane, no inertia).

Equation (dimensionless, stresses by rho_s G d)::

    div( (P / g) grad v ) + phi sin(theta) = 0,     P = phi cos(theta) z

written per control volume in the symmetric positive form the VI needs (residual = gradient of
the dissipation functional)::

    R_v = sum_faces (P/g)_f (v_a - v_b) |f| / h_ab  -  phi sin(theta) |CV|  [+ wall terms]

with the face fluidity the arithmetic mean (g_a + g_b) / 2 (= harmonic mean of P/g) and P
exact on the face. The free surface z = 0 is traction free (no flux: P = 0 there anyway); the
rough floor z = H (v = 0) is a face at dz/2 below the last node row, with the exact floor
pressure P(H) and g taken from the last row (dg/dz = 0 there makes this second order). Side
walls: ``ngfpetsc.wall_friction``.
"""
from __future__ import annotations

import numpy as np

from .assembly import Patch, JacobianCOO
from .grid import G, V
from .rheology import pressure


def gravity_load(p: Patch, coo: JacobianCOO | None = None):
    """Downslope weight ``- phi sin(theta) |CV|`` on every owned node (no Jacobian)."""
    p.add_nodal(V, p.own, -p.phi * np.sin(p.theta) * p.area(p.own))


def mean_face_fluidity(p: Patch, f) -> tuple[np.ndarray, tuple]:
    """The scheme's face fluidity, the arithmetic mean ``gbar = (g_a + g_b) / 2``, and the
    nodes it is a combination of with their weights, ((a, 1/2), (b, 1/2))."""
    return 0.5 * (p.g[f.a] + p.g[f.b]), ((f.a, 0.5), (f.b, 0.5))


def shear_flux(p: Patch, coo: JacobianCOO | None = None, face_fluidity=mean_face_fluidity):
    """Two-point flux ``D = (P/gbar) (v_a - v_b) |f|/h`` on every interior face.

    ``face_fluidity(p, faces)``: gbar on each face and the nodes it combines, ((nodes,
    weights), ...), gbar = sum of weight g(node) (:func:`mean_face_fluidity`, the scheme; a
    study may give another, ``runs/accuracy/order_experiments``): dD/dg_node = -D/gbar weight.
    """
    f = p.faces
    gbar, combination = face_fluidity(p, f)
    c = f.P * f.ratio / gbar
    dv = p.v[f.a] - p.v[f.b]
    D = c * dv
    p.add_flux(V, f, D)
    if coo is None:
        return
    dDdg = -D / gbar
    ra, rb = 2 * f.a + V, 2 * f.b + V
    for row, sign in ((ra, 1.0), (rb, -1.0)):
        coo.add(row, ra, sign * c)
        coo.add(row, rb, -sign * c)
        for node, weight in combination:
            coo.add(row, 2 * node + G, sign * dDdg * weight)


def floor_no_slip(p: Patch, coo: JacobianCOO | None = None):
    """Rough floor: flux through z = H to v = 0, ``D = (P_H / g) v |f| / (dz/2)``."""
    gr = p.grid
    nodes = p.own[p.j[p.own] == gr.nz - 1]
    if nodes.size == 0:
        return
    P_H = pressure(p.phi, p.theta, gr.H)
    c = P_H * gr.cv_width(p.i[nodes]) / (0.5 * gr.dz) / p.g[nodes]
    D = c * p.v[nodes]
    p.add_nodal(V, nodes, D)
    if coo is not None:
        coo.add(2 * nodes + V, 2 * nodes + V, c)
        coo.add(2 * nodes + V, 2 * nodes + G, -D / p.g[nodes])
