"""Steady non-local fluidity law for g (multiplied-through form, no singularity at mu_s).

Equation (dimensionless, fluidity by sqrt(G/d))::

    - A^2 lap g + c(mu) g - S(mu, P) = 0,      mu = |grad v| / g

with c and S from ``ngfpetsc.rheology`` and homogeneous Neumann conditions (dg/dn = 0) on all
four sides, i.e. no diffusive flux through any boundary face. Per control volume::

    R_g = sum_faces A^2 (g_a - g_b) |f|/h  +  |CV| (c(mu_n) g_n - S(mu_n, P_n))

where mu_n is the mean of the node's face stress ratios (``Patch.stress_ratio``; the nodal
|grad v| / g of ``Patch.gradient`` with ``solver.stress_ratio = "node"`` and for the local law)
and the sqrt(P) inside S is its control-volume mean (``PatchGeometry.P_cell_mean_root``),
exact for the z^(1/2) profile at the free surface (the nodal value with
``solver.source_sqrt_P = "node"``).
"""
from __future__ import annotations

import math
from functools import partial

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


def local_relaxation(p: Patch, m: rh.Material, coo: JacobianCOO | None = None,
                     cell_mean: bool = True):
    """Nodal term ``|CV| (c(mu) g - S(mu, P))`` with its full dependence on v through mu, at
    ``Patch.law_point``: the node's mu and g, or with ``solver.wall_stress_ratio =
    "traction_centroid"`` every wall node's half cell at its centroid (``Patch.wall_half_cell``).

    ``cell_mean``: the sqrt(P) inside S is its exact control-volume mean
    (``PatchGeometry.P_cell_mean_root``); else the nodal value, which leaves an h^(3/2) term in Q*
    (scene key ``solver.source_sqrt_P``)."""
    own = p.own
    mu, g = p.law_point
    P = (p.P_cell_mean_root if cell_mean else p.P_node)[own]
    area = p.area(own)
    c = rh.relaxation_rate(mu, m)
    relax, source = area * c * g, area * rh.local_source(mu, P, m)
    p.add_nodal(G, own, relax - source, size=np.abs(relax) + np.abs(source))
    if coo is None:
        return
    # d/dmu of (c g - S) at fixed g, then chained through mu = s / g
    _add_through_law_point(p, coo, area * c, area * (
        rh.relaxation_rate_dmu(mu, m) * g - rh.local_source_dmu(mu, P, m)))


def _add_through_law_point(p: Patch, coo: JacobianCOO, dR_dg: np.ndarray, dR_dmu: np.ndarray):
    """The Jacobian of the owned g rows of a nodal term R(mu, g) evaluated at
    ``Patch.law_point``: at the nodes through g and mu (``add_through_mu``), at the wall
    nodes' half-cell centroids through g_q = (3 g_0 + g_nb) / 4 and the centroid's mu
    (:func:`_add_through_half_cell_mu`)."""
    row = 2 * p.own + G
    half = p.wall_half_cell
    if half is None:
        coo.add(row, row, dR_dg)
        add_through_mu(p, coo, row, dR_dmu)
        return
    at = half.at
    weight = np.ones_like(dR_dg)
    weight[at] = 0.75
    coo.add(row, row, dR_dg * weight)
    coo.add(row[at], 2 * half.nb + G, 0.25 * dR_dg[at])
    wall = dR_dmu[at]
    dR_dmu = dR_dmu.copy()
    dR_dmu[at] = 0.0          # (zeros keep the structure of the nodes' entries)
    add_through_mu(p, coo, row, dR_dmu)
    _add_through_half_cell_mu(p, coo, row[at], wall, half)


def _add_through_half_cell_mu(p: Patch, coo: JacobianCOO, rows: np.ndarray, dR_dmu: np.ndarray,
                              half):
    """The Jacobian of wall rows through the half cell's centroid mu
    (``assembly.WallHalfCell``): mu_q = |(mu_x,q, mu_z,q)| with
    ``mu_x,q = (mu_x,0 + s mu_face) / 2`` and ``mu_z,q = mu_z,0 + (dx/4) s mu_x,0 dlng/dz``."""
    sr, gr = p.stress_ratio, p.grid
    at, sign = p.geometry.wall_positions
    nodes = p.own[at]
    mu_q = half.mu
    safe = mu_q > 0
    A = dR_dmu * np.divide(half.mux, mu_q, out=np.zeros_like(mu_q), where=safe)
    B = dR_dmu * np.divide(half.muz, mu_q, out=np.zeros_like(mu_q), where=safe)
    quarter = 0.25 * gr.dx
    # through mu_x,0: the wall law's own v and g, and the stencil's share
    c_mux0 = 0.5 * A + B * quarter * sign * half.dlng_dz
    _add_ratio_terms(p, coo, rows, sr.x, at, _add_wall_law_share(p, coo, rows, c_mux0))
    # through mu_z,0
    _add_ratio_terms(p, coo, rows, sr.z, at, B)
    # through the inner face's ratio (v_nb - v_0) / (dx gbar)
    c_face = 0.5 * A * sign
    dv = c_face / (gr.dx * half.gbar)
    dgf = -0.5 * c_face * half.mux_face / half.gbar
    coo.add(rows, 2 * half.nb + V, dv)
    coo.add(rows, 2 * nodes + V, -dv)
    coo.add(rows, 2 * nodes + G, dgf)
    coo.add(rows, 2 * half.nb + G, dgf)
    # through d ln g / dz of the wall column
    c_dl = B * quarter * sign * sr.mux[at] / (2.0 * gr.dz)
    coo.add(rows, 2 * half.down + G, c_dl / p.g[half.down])
    coo.add(rows, 2 * half.up + G, -c_dl / p.g[half.up])


def _add_wall_law_share(p: Patch, coo: JacobianCOO, rows: np.ndarray,
                        coef: np.ndarray) -> np.ndarray:
    """``coef`` times the wall law's share of d mu_x at the wall nodes (``StressRatio.wall``:
    through the node's own v and g) into ``rows`` (one per wall node); returns the coefficient
    left for the stencil's derivative, ``coef (1 - s)``."""
    sr = p.stress_ratio
    nodes = p.own[sr.wall]
    dv_own, dg_own = sr.wall_dmux
    coo.add(rows, 2 * nodes + V, coef * dv_own)
    coo.add(rows, 2 * nodes + G, coef * dg_own)
    return coef * sr.wall_stencil_weight


def _add_ratio_terms(p: Patch, coo: JacobianCOO, rows: np.ndarray, t, pos,
                     coef: np.ndarray):
    """``coef`` times the derivative of one stress-ratio component (``assembly.RatioTerms``
    ``t``) of the owned nodes at positions ``pos`` (an index array, or ``slice(None)`` for
    all), into ``rows`` (one per position)."""
    gbar = t.gbar(p.g)[:, pos]
    dv = coef[None, :] * t.w[:, pos] / gbar
    dg = -0.5 * dv * (t.dv(p.v)[:, pos] / gbar)
    r = rows[None, :]
    coo.add(r, 2 * t.b[:, pos] + V, t.m[:, pos] * dv)
    coo.add(r, 2 * t.a[:, pos] + V, -dv)
    coo.add(r, 2 * t.c0[:, pos] + G, dg)
    coo.add(r, 2 * t.c1[:, pos] + G, dg)


def local_fluidity(p: Patch, m: rh.Material, eps: float, coo: JacobianCOO | None = None):
    """Local rheology (A = 0) with static zones:
    ``|CV| ((mu_2 - mu) g - sqrt(P) I_0 s / (mu_s + s))``.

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
    area = p.area(own)
    s, ds = smooth_excess(mu - m.mu_s, eps)
    c = np.sqrt(p.P_node[own]) * m.I_0
    M = m.mu_s + s
    r = m.mu_2 - mu
    first, second = area * r * g, area * c * s / M
    # the row's scale includes |d second / d ln mu|: next to the kink (|mu - mu_s| < eps) the
    # source changes mu_s / eps times faster than its size, and the rounding of mu there
    # (1e-16 relative, more where |grad v| cancels) alone leaves a residual of 1e-9 of the terms
    sensitivity = area * c * ds * m.mu_s / M**2 * mu
    p.add_nodal(G, own, first - second, size=np.abs(first) + np.abs(second) + sensitivity)
    if coo is None:
        return
    row = 2 * own + G
    coo.add(row, row, area * r)
    add_through_mu(p, coo, row, area * (-g - c * ds * m.mu_s / M**2))


def smooth_excess(q: np.ndarray, eps: float) -> tuple[np.ndarray, np.ndarray]:
    """``s = (q + sqrt(q^2 + eps^2)) / 2``, the smoothed (q)_+, and ds/dq, without cancellation.

    For q < 0 the textbook form subtracts two numbers of size |q| to get s ~ eps^2 / (4 |q|):
    at eps = 1e-4 and q = -0.38 it keeps 8 digits, and that rounding was the floor (1e-9) of
    the local law's residual. Here s = eps^2 / (2 (r - q)) for q < 0 (r = sqrt(q^2 + eps^2),
    the same number since (q + r)(r - q) = eps^2), and ds/dq = (1 + q / r) / 2 = s / r.
    eps = 0 gives the kink itself, (q)_+ and its one-sided derivative.

    >>> s, ds = smooth_excess(np.array([-0.38, 0.0, 0.2]), 1e-4)
    >>> (float(s[0]) == 1e-8 / (2 * (np.hypot(0.38, 1e-4) + 0.38)), float(s[1]),
    ...  round(float(s[2]), 6))
    (True, 5e-05, 0.2)
    """
    if eps <= 0:
        return np.maximum(q, 0.0), (q > 0).astype(float)
    r = np.sqrt(q * q + eps * eps)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(q >= 0, 0.5 * (q + r), eps * eps / (2.0 * (r - q)))
    return s, s / r


def local_fluidity_eps_ratio(mu: np.ndarray, m: rh.Material, eps_old: float,
                             eps_new: float) -> np.ndarray:
    """g(mu, eps_new) / g(mu, eps_old) of the ``local_fluidity`` root at a fixed stress ratio mu.

    The root is g = sqrt(P) I_0 S(mu) / (mu_2 - mu), S = s / (mu_s + s), so at fixed mu the
    ratio is S(mu, eps_new) / S(mu, eps_old): 1 + O(eps^2 / (mu - mu_s)^2) in a flowing zone
    and (eps_new / eps_old)^2 in a static zone, where the creep g ~ eps^2 / (4 |mu - mu_s|)
    (``local_fluidity``). The stress of a static zone hardly depends on eps, its creep does:
    this is the factor by which a step of the eps continuation rescales g (and, at fixed
    ell = v / h(g), the creeping v with it).

    >>> m = rh.Material()
    >>> r = local_fluidity_eps_ratio(np.array([0.2, m.mu_s + 0.2]), m, 2e-3, 1e-3)
    >>> round(float(r[0]), 4), round(float(r[1]), 4)           # static: 1/4; flowing: ~1
    (0.25, 1.0)
    """
    return _excess_share(mu, m, eps_new) / _excess_share(mu, m, eps_old)


def _excess_share(mu: np.ndarray, m: rh.Material, eps: float) -> np.ndarray:
    """S(mu) = s / (mu_s + s), s the smoothed (mu - mu_s)_+ (``smooth_excess``): the local law's
    source without its sqrt(P) I_0."""
    s = smooth_excess(mu - m.mu_s, eps)[0]
    return s / (m.mu_s + s)


def local_fluidity_root(gdot: np.ndarray, P: np.ndarray, m: rh.Material, eps: float,
                        newton_steps: int = 4) -> np.ndarray:
    """The g that zeroes the ``local_fluidity`` row for a given shear rate gdot = |grad v|.

    With mu = gdot / g the row says ``gdot = Gamma(mu) = mu sqrt(P) I_0 S(mu) / (mu_2 - mu)``,
    S(mu) = s / (mu_s + s). Gamma rises from 0 at mu = 0 to infinity at mu = mu_2, so every
    gdot >= 0 has exactly one root mu in [0, mu_2): bracketed by bisection until the bracket is
    2^-8 eps wide (at least 20 halvings), well inside the smoothed kink's width eps, then
    ``newton_steps`` Newton steps on F(mu) = mu c S(mu) - gdot (mu_2 - mu), c = sqrt(P) I_0,
    each kept only inside the bracket; g = c S(mu) / (mu_2 - mu) (> 0 even where gdot = 0).
    Vectorised over nodes. (64 halvings alone, the earlier form, were 29 % of a Fig. 2
    local-law solve: the elimination runs at every trial point of the merit search.)

    >>> m = rh.Material()
    >>> g = local_fluidity_root(np.array([0.0, 1e-3, 1.0]), np.array([4.0, 4.0, 4.0]), m, 1e-4)
    >>> bool(np.all(g > 0)), bool(np.all(np.diff(g) > 0))
    (True, True)
    >>> mu = 1.0 / g[2]                         # flowing: the mu(I) law, I = gdot / sqrt(P)
    >>> I = 0.5                                 # (the regularisation changes it by eps^2 / q^2)
    >>> abs(mu - (m.mu_s + (m.mu_2 - m.mu_s) * I / (m.I_0 + I))) < 1e-6
    True
    """
    c = np.sqrt(P) * m.I_0
    halvings = min(64, max(20, math.ceil(math.log2(m.mu_2 / eps)) + 8))
    lo, hi = np.zeros_like(gdot), np.full_like(gdot, m.mu_2)
    for _ in range(halvings):       # a loop over halvings, vectorised over the nodes
        mid = 0.5 * (lo + hi)
        over = mid * c * _excess_share(mid, m, eps) > gdot * (m.mu_2 - mid)
        hi, lo = np.where(over, mid, hi), np.where(over, lo, mid)
    mu = 0.5 * (lo + hi)
    for _ in range(newton_steps):
        s, ds = smooth_excess(mu - m.mu_s, eps)
        M = m.mu_s + s
        F = mu * c * s / M - gdot * (m.mu_2 - mu)
        dF = c * s / M + mu * c * ds * m.mu_s / M**2 + gdot
        with np.errstate(divide="ignore", invalid="ignore"):
            step = mu - F / dF
        mu = np.where((step >= lo) & (step <= hi), step, mu)
    return c * _excess_share(mu, m, eps) / (m.mu_2 - mu)


def dynamic_relaxation(p: Patch, m: rh.Material, coo: JacobianCOO | None = None):
    """Nodal term ``|CV| (k(mu) g + b mu g^2 / sqrt(P))`` of the dynamic form's right-hand side.

    With ``nonlocal_diffusion`` the g row is ``-(A^2 lap g - k g - b mu g^2 / sqrt(P))``, i.e.
    minus the rate ``t_0 dg/dt`` of the dynamic form; its zeros are the dynamic form's steady
    states. k = ``rheology.dynamic_rate`` is smooth through mu = mu_s (no kink). The singular
    weight 1 / sqrt(P) enters as its exact control-volume mean (``PatchGeometry.inv_sqrt_P_cv``), so
    the top row's sink is integrated exactly instead of at the midpoint.
    """
    own = p.own
    mu, g = p.law_point
    w = p.inv_sqrt_P_cv[own]                 # the control-volume mean of 1 / sqrt(P)
    area = p.area(own)
    k = rh.dynamic_rate(mu, m)
    lin, quad = area * k * g, area * m.b * mu * g * g * w
    p.add_nodal(G, own, lin + quad, size=np.abs(lin) + np.abs(quad))
    if coo is None:
        return
    _add_through_law_point(p, coo, area * (k + 2.0 * m.b * mu * g * w),
                           area * (rh.dynamic_rate_dmu(mu, m) * g + m.b * g * g * w))


def fluidity_rate(p: Patch, t0: float, coo: JacobianCOO | None = None):
    """The time-derivative term ``|CV| t_0 dg/dt`` of the dynamic form's g rows.

    With ``nonlocal_diffusion`` and ``dynamic_relaxation`` the g row becomes
    ``|CV| (t_0 dg/dt - A^2 lap g + k g + b mu g^2 / sqrt(P))``: the dynamic form written as
    PETSc TS's implicit function F(t, U, U') = 0 (the v rows have no time derivative: the
    velocity is in quasi-static equilibrium). The unknown is ln g, so dg/dt = g d(ln g)/dt,
    with d(ln g)/dt and TS's shift a = dU'/dU on the patch (``Patch.lng_dot``, ``Patch.shift``,
    set by ``HeapFlowProblem.ifunction``); in a SNES solve there is no U' and the term
    vanishes, leaving the steady equations of the dynamic form.
    Jacobian in the physical g column (``CSRPattern.values`` multiplies it by g):
    ``|CV| t_0 (shift + d(ln g)/dt)``.
    """
    if p.lng_dot is None:
        return
    own = p.own
    udot = p.lng_dot[own]
    area = p.area(own)
    p.add_nodal(G, own, area * t0 * p.g[own] * udot)
    if coo is not None:
        row = 2 * own + G
        coo.add(row, row, area * t0 * (p.shift + udot))


def add_through_mu(p: Patch, coo: JacobianCOO, rows: np.ndarray, dR_dmu: np.ndarray):
    """Add the Jacobian of rows that depend on the owned nodes' stress ratio mu.

    Face form (``Patch.stress_ratio``, mu = |(mu_x, mu_z)|, each component
    ``sum_k w_k (m_k v_b - v_a) / gbar_k``, ``gbar_k = (g_c0 + g_c1) / 2``,
    ``assembly.RatioTerms``): dmu = (mu_x dmu_x + mu_z dmu_z) / mu, with
    ``d/dv_b = m w / gbar``, ``d/dv_a = -w / gbar`` and
    ``d/dg_c0 = d/dg_c1 = -(w / 2) (m v_b - v_a) / gbar^2``.
    Nodal form (mu = |grad v| / g): dmu/dg = -mu / g on the node itself;
    dmu/dv_k = (v_x w_x,k + v_z w_z,k) / (s g) over the gradient stencil.
    Both are 0 where mu = 0. At wall nodes whose mu_x the wall law fixes
    (``StressRatio.wall``) the x component's stencil derivative is weighted by 1 - s and the
    law's share enters through the node's own v and g (``StressRatio.wall_dmux``).
    """
    if not p.geometry.face_stress_ratio:
        return _add_through_nodal_mu(p, coo, rows, dR_dmu)
    sr = p.stress_ratio
    mu = sr.mu
    for comp, t in ((sr.mux, sr.x), (sr.muz, sr.z)):
        d = dR_dmu * np.divide(comp, mu, out=np.zeros_like(mu), where=mu > 0)
        if t is sr.x and sr.wall is not None:
            d[sr.wall] = _add_wall_law_share(p, coo, rows[sr.wall], d[sr.wall])
        _add_ratio_terms(p, coo, rows, t, slice(None), d)


def _add_through_nodal_mu(p: Patch, coo: JacobianCOO, rows: np.ndarray, dR_dmu: np.ndarray):
    g = p.g[p.own]
    coo.add(rows, rows, -dR_dmu * p.mu / g)
    grad = p.gradient
    sg = grad.s * g
    inv = np.divide(1.0, sg, out=np.zeros_like(grad.s), where=sg > 1e-280)
    tiny = (grad.s > 0) & ~(sg > 1e-280)   # s g ~ g^2 underflows: a creeping tail near yield
    for nb, w, comp in ((grad.nbx, grad.wx, grad.vx), (grad.nbz, grad.wz, grad.vz)):
        d = dR_dmu * comp * inv
        d[tiny] = dR_dmu[tiny] * ((comp[tiny] / grad.s[tiny]) / g[tiny])   # in a safe order
        coo.add(rows[None, :], 2 * nb + V, d[None, :] * w)


def fluidity_terms(effects, m: rh.Material, cell_mean: bool = True) -> tuple[list, list]:
    """The g-row terms of the scene's law (``effects.rheology``, ``effects.form``):
    (terms, added with the momentum's; row weights, applied after every term but the wall
    row replacements).

    * non-local steady (default): :func:`nonlocal_diffusion` (A > 0) and
      :func:`local_relaxation` (``cell_mean``: its sqrt(P) as the control-volume mean);
    * dynamic form: the diffusion, :func:`dynamic_relaxation` and :func:`fluidity_rate`;
    * local law (``local_eps`` > 0): :func:`local_fluidity` alone (the exact local law,
      eps = 0 with A = 0, is the relaxation term without diffusion);
    * every law but the regularised local one: the row weight :func:`pole_free_weight`.

    A new law: its pointwise functions in ``rheology``, its name in ``rheology.LAWS``, its
    terms here.
    """
    terms = []
    if m.A > 0:
        terms.append(partial(nonlocal_diffusion, A=m.A))
    regularised_local = effects.rheology == "local" and effects.local_eps > 0
    if effects.form == "dynamic":
        terms.append(partial(dynamic_relaxation, m=m))
        terms.append(partial(fluidity_rate, t0=float(effects.t0)))
    elif regularised_local:
        terms.append(partial(local_fluidity, m=m, eps=float(effects.local_eps)))
    else:
        terms.append(partial(local_relaxation, m=m, cell_mean=cell_mean))
    weights = [] if regularised_local else [partial(pole_free_weight, m=m)]
    return terms, weights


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
    coo.scale_rows(row, w)
    add_through_mu(p, coo, row, -2.0 * r * R)      # R dw/dmu
