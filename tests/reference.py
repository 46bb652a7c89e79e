"""Independent references for the tests (scipy only: no ngfpetsc discretisation inside)."""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import quad

from ngfpetsc import rheology as rh


def bagnold_velocity(z, H, theta, m: rh.Material):
    """Local rheology, frictionless walls: v = (2/3) I sqrt(phi cos theta) (H^1.5 - z^1.5)."""
    t = math.tan(theta)
    inertial = m.I_0 * (t - m.mu_s) / (m.mu_2 - t)
    return (2.0 / 3.0 * inertial * math.sqrt(m.phi * math.cos(theta))
            * (H**1.5 - np.asarray(z) ** 1.5))


def nonlocal_column(z, H, theta, m: rh.Material):
    """Frictionless walls, A > 0: mu = tan(theta) exactly and g solves the linear problem

        A^2 g'' - c g = -c g_loc(z),   g'(0) = g'(H) = 0,   g_loc = G0 sqrt(z)

    With k = sqrt(c)/A its Neumann Green's function gives, with I1 = int_0^z cosh(k s) g_loc,
    I2 = int_z^H cosh(k (H - s)) g_loc (adaptive quadrature, the sqrt weight handled exactly)::

        g(z)  = k / sinh(kH) [cosh(k (H - z)) I1 + cosh(k z) I2]
        g'(z) = k^2 / sinh(kH) [-sinh(k (H - z)) I1 + sinh(k z) I2]

    and integrating the ODE from z to H, v(z) = tan(theta) int_z^H g
    = tan(theta) [ (2/3) G0 (H^1.5 - z^1.5) - (A^2 / c) g'(z) ]. Returns (v, g) at z.
    """
    t = math.tan(theta)
    c = float(rh.relaxation_rate(t, m))
    k = math.sqrt(c) / m.A
    G0 = m.I_0 * (t - m.mu_s) / (t * (m.mu_2 - t)) * math.sqrt(m.phi * math.cos(theta))
    z = np.atleast_1d(np.asarray(z, dtype=float))
    g = np.empty_like(z)
    dg = np.empty_like(z)
    opts = dict(epsabs=0.0, epsrel=1e-13, limit=200)
    for n, zz in enumerate(z):
        I1 = quad(lambda s: np.cosh(k * s), 0.0, zz, weight="alg", wvar=(0.5, 0.0), **opts)[0]
        I2 = quad(lambda s: np.cosh(k * (H - s)) * np.sqrt(s), zz, H, **opts)[0]
        I1, I2 = G0 * I1, G0 * I2
        g[n] = k / math.sinh(k * H) * (math.cosh(k * (H - zz)) * I1 + math.cosh(k * zz) * I2)
        dg[n] = k**2 / math.sinh(k * H) * (-math.sinh(k * (H - zz)) * I1 + math.sinh(k * zz) * I2)
    v = t * (2.0 / 3.0 * G0 * (H**1.5 - z**1.5) - m.A**2 / c * dg)
    return v, g


def column_bvp(H, theta, m: rh.Material, form: str = "steady", tol: float = 1e-10):
    """Frictionless walls, A > 0, either form, by collocation (scipy.integrate.solve_bvp).

    mu = tan(theta) exactly and g solves, with g'(0) = g'(H) = 0 and P = phi cos(theta) z
    (SPEC.md section 1)::

        steady:   A^2 g'' = c (g - g_loc),          c = dmu (mu - mu_s) / (mu_2 - mu)
        dynamic:  A^2 g'' = k g + b mu g^2 / sqrt(P),  k = dmu (mu_s - mu) / (mu_2 - mu)

    (the dynamic form's steady state; b = dmu / I_0). Both have the homogeneous solution
    g_loc = G0 sqrt(z). The dynamic equation's g^2 / sqrt(P) is singular at z = 0; in the
    variable s = sqrt(z) both are regular: dg/ds = 2 s g', d(g')/ds = 2 s g''. The solution
    also carries int_0^z g and int_0^z z g, so that v(z) = mu int_z^H g and
    Q* = int_0^H v dz = mu int_0^H z g dz. Returns (v(z), g(z), Q*) as callables of z and a
    float. The trivial root g = 0 of the dynamic form is avoided by starting from g_loc.
    """
    from scipy.integrate import solve_bvp
    t = math.tan(theta)
    dmu = m.mu_2 - m.mu_s
    b = dmu / m.I_0
    c = dmu * (t - m.mu_s) / (m.mu_2 - t)
    sqrt_pc = math.sqrt(m.phi * math.cos(theta))
    G0 = m.I_0 * (t - m.mu_s) / (t * (m.mu_2 - t)) * sqrt_pc

    def rhs(s, y):
        g, dg = y[0], y[1]
        if form == "steady":
            d2 = 2.0 * s * c * (g - G0 * s) / m.A**2
        else:
            d2 = 2.0 / m.A**2 * (-c * s * g + b * t * g**2 / sqrt_pc)
        return np.vstack([2.0 * s * dg, d2, 2.0 * s * g, 2.0 * s**3 * g])

    def bc(ya, yb):
        return np.array([ya[1], yb[1], ya[2], ya[3]])

    s = np.linspace(0.0, math.sqrt(H), 400)
    guess = np.vstack([G0 * s, np.zeros_like(s), G0 * s**3 * 2 / 3, G0 * s**5 * 2 / 5])
    res = solve_bvp(rhs, bc, s, guess, tol=tol, max_nodes=200000)
    if not res.success:
        raise RuntimeError(f"solve_bvp ({form}): {res.message}")
    total = res.sol(math.sqrt(H))

    def v(z):
        return t * (total[2] - res.sol(np.sqrt(np.asarray(z, dtype=float)))[2])

    def g(z):
        return res.sol(np.sqrt(np.asarray(z, dtype=float)))[0]

    return v, g, float(t * total[3])
