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
    row = 2 * own + G
    coo.add(row, row, area * c)
    # d/dmu of (c g - S) at fixed g, then chained through mu = s / g
    add_through_mu(p, coo, row,
                   area * (rh.relaxation_rate_dmu(mu, m) * g - rh.local_source_dmu(mu, P, m)))


def local_fluidity(p: Patch, m: rh.Material, eps: float, coo: JacobianCOO | None = None):
    """Local rheology (A = 0) with static zones: ``|CV| ((mu_2 - mu) g - sqrt(P) I_0 s / (mu_s + s))``.

    The mu(I) law says g = g_loc(mu, P) = sqrt(P) I_0 (mu - mu_s)_+ / (mu (mu_2 - mu)), and
    g = 0 (rigid, P/g infinite) wherever mu <= mu_s. With ln g as the unknown g = 0 is out of
    reach, so the kink (mu - mu_s)_+ is replaced by the smooth
    ``s = ((mu - mu_s) + sqrt((mu - mu_s)^2 + eps^2)) / 2`` (``effects.local_eps``) and mu in
    the denominator by mu_s + s (= mu where mu > mu_s: the same law there; bounded where a
    static zone has mu -> 0). In a static zone g is then ~ sqrt(P) I_0 eps^2 /
    (4 |mu - mu_s| mu_s (mu_2 - mu)), a creep that vanishes like eps^2; in the flowing zone
    g = g_loc (1 + O(eps^2 / (mu - mu_s)^2)). (``local_eps = 0``, the exact law, uses
    ``local_relaxation`` with A = 0 instead: it needs g > 0 everywhere, e.g. frictionless
    walls, and is what the Bagnold test checks.) The row is multiplied by (mu_2 - mu) (no
    spurious root at mu = mu_2, unlike ``pole_free_weight``, which is not applied here).
    """
    own = p.own
    g = p.g[own]
    mu = p.mu
    P = p.P_node[own]
    area = p.area(own)
    q = mu - m.mu_s
    if eps > 0:
        root = np.sqrt(q * q + eps * eps)
        s, ds = 0.5 * (q + root), 0.5 * (1.0 + q / root)
    else:
        s, ds = np.maximum(q, 0.0), (q > 0).astype(float)
    c = np.sqrt(P) * m.I_0
    M = m.mu_s + s
    r = m.mu_2 - mu
    first, second = area * r * g, area * c * s / M
    p.add_nodal(G, own, first - second, size=np.abs(first) + np.abs(second))
    if coo is None:
        return
    row = 2 * own + G
    coo.add(row, row, area * r)
    add_through_mu(p, coo, row, area * (-g - c * ds * m.mu_s / M**2))


def dynamic_relaxation(p: Patch, m: rh.Material, coo: JacobianCOO | None = None):
    """Nodal term ``|CV| (k(mu) g + b mu g^2 / sqrt(P))`` of the dynamic form's right-hand side.

    With ``nonlocal_diffusion`` the g row is ``-(A^2 lap g - k g - b mu g^2 / sqrt(P))``, i.e.
    minus the rate ``t_0 dg/dt`` of the dynamic form; its zeros are the dynamic form's steady
    states. k = ``rheology.dynamic_rate`` is smooth through mu = mu_s (no kink).
    """
    own = p.own
    g = p.g[own]
    mu = p.mu
    sq = np.sqrt(p.P_node[own])
    area = p.area(own)
    k = rh.dynamic_rate(mu, m)
    lin, quad = area * k * g, area * m.b * mu * g * g / sq
    p.add_nodal(G, own, lin + quad, size=np.abs(lin) + np.abs(quad))
    if coo is None:
        return
    row = 2 * own + G
    coo.add(row, row, area * (k + 2.0 * m.b * mu * g / sq))
    add_through_mu(p, coo, row, area * (rh.dynamic_rate_dmu(mu, m) * g + m.b * g * g / sq))


class FluidityRate:
    """The time-derivative term ``|CV| t_0 dg/dt`` of the dynamic form's g rows.

    With ``nonlocal_diffusion`` and ``dynamic_relaxation`` the g row becomes
    ``|CV| (t_0 dg/dt - A^2 lap g + k g + b mu g^2 / sqrt(P))``: the dynamic form written as
    PETSc TS's implicit function F(t, U, U') = 0 (the v rows have no time derivative: the
    velocity is in quasi-static equilibrium). The unknown is ln g, so dg/dt = g d(ln g)/dt.
    ``ngfpetsc.dynamic`` sets ``lng_dot`` (the TS's U' on the ghosted patch, g components) and
    ``shift`` (TS's a = dU'/dU) before each evaluation; outside a time step both are zero and
    the term vanishes, leaving the steady equations of the dynamic form.
    Jacobian in the physical g column (``JacobianCOO.chain_state`` multiplies it by g):
    ``|CV| t_0 (shift + d(ln g)/dt)``.
    """

    def __init__(self, t0: float):
        self.t0 = t0
        self.shift = 0.0
        self.lng_dot = None

    def __call__(self, p: Patch, coo: JacobianCOO | None = None):
        if self.lng_dot is None:
            return
        own = p.own
        udot = self.lng_dot[own]
        area = p.area(own)
        p.add_nodal(G, own, area * self.t0 * p.g[own] * udot)
        if coo is not None:
            row = 2 * own + G
            coo.add(row, row, area * self.t0 * (self.shift + udot))


def add_through_mu(p: Patch, coo: JacobianCOO, rows: np.ndarray, dR_dmu: np.ndarray):
    """Add the Jacobian of rows that depend on the owned nodes' mu = |grad v| / g.

    dmu/dg = -mu / g on the node itself; dmu/dv_k = (v_x w_x,k + v_z w_z,k) / (s g) over the
    gradient stencil (0 where s = |grad v| = 0).
    """
    g = p.g[p.own]
    coo.add(rows, rows, -dR_dmu * p.mu / g)
    grad = p.gradient
    inv = np.divide(1.0, grad.s * g, out=np.zeros_like(grad.s), where=grad.s > 0)
    for nb, w, comp in ((grad.nbx, grad.wx, grad.vx), (grad.nbz, grad.wz, grad.vz)):
        coo.add(rows[None, :], 2 * nb + V, (dR_dmu * comp * inv)[None, :] * w)


def pole_free_weight(p: Patch, m: rh.Material, coo: JacobianCOO | None = None):
    """Multiply every g row by ``w = (mu_2 - mu)^2`` (after all g-row terms are in).

    In the physical domain (mu < mu_2) this changes nothing but the rows' scale. It removes the
    poles of c and S at mu = mu_2: ``w c g = dmu |mu - mu_s| (mu_2 - mu) g`` and
    ``w S = dmu I_0 sqrt(P) (mu - mu_s)_+^2 / mu`` are finite for every mu, and the local part
    of the weighted row is < 0 for mu >= mu_2 (P > 0). Newton iterates may then pass through
    mu > mu_2 without a domain error. (The diffusion term can balance the local part, so a root
    with mu >= mu_2 at a node is possible; the convergence test rejects any such state.)
    Jacobian: ``d(w R) = w dR + R dw``, dw/dmu = -2 (mu_2 - mu), chained through mu = s / g.
    """
    own = p.own
    row = 2 * own + G
    mu = p.mu
    r = m.mu_2 - mu
    w = r * r
    R = p.R[row].copy()
    p.R[row] = w * R
    p.R_abs[row] *= w
    if coo is None:
        return
    coo.scale_rows(row, w, n_rows=p.R.size)
    add_through_mu(p, coo, row, -2.0 * r * R)      # R dw/dmu
