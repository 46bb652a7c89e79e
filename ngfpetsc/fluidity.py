"""Steady non-local fluidity law for g (multiplied-through form, no singularity at mu_s).

Equation (dimensionless, fluidity by sqrt(G/d))::

    - A^2 lap g + c(mu) g - S(mu, P) = 0,      mu = |grad v| / g

with c and S from ``ngfpetsc.rheology`` and homogeneous Neumann conditions (dg/dn = 0) on all
four sides, i.e. no diffusive flux through any boundary face. Per control volume::

    R_g = sum_faces A^2 (g_a - g_b) |f|/h  +  |CV| (c(mu_n) g_n - S(mu_n, P_n))

where mu_n uses the second-order nodal gradient of ``Patch.gradient``.
"""
from __future__ import annotations

import numpy as np

from . import rheology as rh
from .assembly import Patch, JacobianCOO
from .grid import G, V


def nonlocal_diffusion(p: Patch, A: float, coo: JacobianCOO | None = None):
    """Two-point flux ``D = A^2 (g_a - g_b) |f|/h`` on every interior face."""
    f = p.faces
    c = A**2 * f.ratio
    p.add_flux(G, f, c * (p.g[f.a] - p.g[f.b]))
    if coo is not None:
        ga, gb = 2 * f.a + G, 2 * f.b + G
        coo.add(ga, ga, c)
        coo.add(ga, gb, -c)
        coo.add(gb, gb, c)
        coo.add(gb, ga, -c)


def local_relaxation(p: Patch, m: rh.Material, coo: JacobianCOO | None = None):
    """Nodal term ``|CV| (c(mu) g - S(mu, P))`` with its full dependence on v through mu."""
    own = p.own
    g = p.g[own]
    mu = p.mu
    P = p.P_node[own]
    area = p.area(own)
    c = rh.relaxation_rate(mu, m)
    relax, source = area * c * g, area * rh.local_source(mu, P, m)
    p.add_nodal(G, own, relax - source, size=np.abs(relax) + np.abs(source))
    if coo is None:
        return
    # d/dmu of (c g - S) at fixed g, then chain through mu = s / g
    dmu = area * (rh.relaxation_rate_dmu(mu, m) * g - rh.local_source_dmu(mu, P, m))
    row = 2 * own + G
    coo.add(row, row, area * c - dmu * mu / g)
    grad = p.gradient
    s = grad.s
    inv = np.divide(1.0, s * g, out=np.zeros_like(s), where=s > 0)
    for nb, w, comp in ((grad.nbx, grad.wx, grad.vx), (grad.nbz, grad.wz, grad.vz)):
        coo.add(row[None, :], 2 * nb + V, dmu[None, :] * comp[None, :] * w * inv[None, :])
