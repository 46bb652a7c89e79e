"""Independent references for the tests (scipy only: no ngfpetsc discretisation inside)."""
from __future__ import annotations

import math

import numpy as np
from scipy.integrate import quad

from ngfpetsc import rheology as rh


def bagnold_velocity(z, H, theta, m: rh.Material):
    """Local rheology, frictionless walls: v = (2/3) I sqrt(phi cos theta) (H^1.5 - z^1.5)."""
    t = math.tan(theta)
    I = m.I_0 * (t - m.mu_s) / (m.mu_2 - t)
    return 2.0 / 3.0 * I * math.sqrt(m.phi * math.cos(theta)) * (H**1.5 - np.asarray(z) ** 1.5)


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
