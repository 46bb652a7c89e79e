"""Pointwise constitutive laws of the non-local granular fluidity (NGF) model.

Everything here is dimensionless (lengths by d, stresses by rho_s G d, fluidity by
sqrt(G/d)) and PETSc-free: plain vectorised numpy, testable on its own.

Laws
----
Flow rule (antiplane shear)::

    tau = (P / g) grad v,     mu = |tau| / P = |grad v| / g,     gdot = |grad v|

Local fluidity (inertial mu(I) rheology written through the fluidity)::

    g_loc(mu, P) = sqrt(P) I_0 (mu - mu_s) / (mu (mu_2 - mu))    for mu > mu_s, else 0

Cooperativity length::

    xi(mu) = A sqrt((mu_2 - mu) / (dmu |mu - mu_s|)),    dmu = mu_2 - mu_s

Steady non-local rheology ``g = g_loc + xi^2 lap g``, multiplied through by 1/xi^2 so that
nothing is singular at mu = mu_s::

    A^2 lap g = c(mu) g - S(mu, P)
    c(mu)    = dmu |mu - mu_s| / (mu_2 - mu)                     (relaxation rate)
    S(mu, P) = c(mu) g_loc(mu, P)
             = dmu I_0 sqrt(P) (mu - mu_s)_+^2 / (mu (mu_2 - mu)^2)   (local source)

``S`` is C^1 in mu; ``c`` has a kink at mu = mu_s, where Newton uses the one-sided
derivative (a semismooth generalised derivative).

Examples
--------
>>> import numpy as np
>>> m = Material()
>>> bool(g_loc(np.array([0.3]), np.array([1.0]), m)[0] == 0.0)   # below yield: no local fluidity
True
>>> mu = np.array([0.5]); P = np.array([2.0])
>>> bool(np.allclose(local_source(mu, P, m)[0], relaxation_rate(mu, m)[0] * g_loc(mu, P, m)))
True
"""
from __future__ import annotations

import math
from dataclasses import dataclass, asdict

import numpy as np

LAWS = ("nonlocal", "local")
"""The constitutive laws a scene can choose (``effects.rheology``): the NGF model and the
local mu(I) law (A = 0). Each law's g rows are ``fluidity.fluidity_terms``."""


def pressure_gradient(phi: float, theta: float) -> float:
    """dP/dz = phi cos(theta): the hydrostatic pressure's growth with depth below the free
    surface (units rho_s g; theta in radians)."""
    return phi * math.cos(theta)


def pressure(phi: float, theta: float, z):
    """The hydrostatic pressure P = phi cos(theta) z at depth z below the free surface (units
    rho_s g d; z a number or an array): the one place the model's P is written.

    >>> round(pressure(0.62, 0.0, 10.0), 12)
    6.2
    """
    return pressure_gradient(phi, theta) * z


@dataclass(frozen=True)
class Material:
    """Material constants of the NGF model (glass beads by default, SPEC.md table).

    Attributes
    ----------
    mu_s : static yield stress ratio.
    mu_2 : limiting stress ratio at large inertial number (mu_2 > mu_s).
    I_0  : rate parameter of the local rheology.
    A    : non-local amplitude (A = 0 is the local inertial rheology).
    phi  : solid volume fraction (enters P = phi cos(theta) z and the load phi sin(theta)).
    """

    mu_s: float = 0.3819
    mu_2: float = 0.6435
    I_0: float = 0.279
    A: float = 0.48
    phi: float = 0.62

    @property
    def dmu(self) -> float:
        """mu_2 - mu_s."""
        return self.mu_2 - self.mu_s

    @property
    def b(self) -> float:
        """dmu / I_0, the coefficient of the dynamic form."""
        return self.dmu / self.I_0

    def asdict(self) -> dict:
        return asdict(self)


def g_loc(mu, P, m: Material):
    """Local fluidity ``sqrt(P) I_0 (mu - mu_s) / (mu (mu_2 - mu))`` (0 for mu <= mu_s)."""
    mu = np.asarray(mu, dtype=float)
    q = np.maximum(mu - m.mu_s, 0.0)
    return np.sqrt(P) * m.I_0 * q / (np.maximum(mu, 1e-300) * (m.mu_2 - mu))


def relaxation_rate(mu, m: Material):
    """``c(mu) = dmu |mu - mu_s| / (mu_2 - mu)``: rate at which g relaxes to g_loc."""
    mu = np.asarray(mu, dtype=float)
    return m.dmu * np.abs(mu - m.mu_s) / (m.mu_2 - mu)


def relaxation_rate_dmu(mu, m: Material):
    """d c / d mu (one-sided at the kink mu = mu_s: the derivative from above)."""
    mu = np.asarray(mu, dtype=float)
    r = m.mu_2 - mu
    sgn = np.where(mu >= m.mu_s, 1.0, -1.0)
    return m.dmu * (sgn / r + np.abs(mu - m.mu_s) / r**2)


def local_source(mu, P, m: Material):
    """``S(mu, P) = c(mu) g_loc(mu, P) = dmu I_0 sqrt(P) (mu-mu_s)_+^2 / (mu (mu_2-mu)^2)``."""
    mu = np.asarray(mu, dtype=float)
    q = np.maximum(mu - m.mu_s, 0.0)
    r = m.mu_2 - mu
    return m.dmu * m.I_0 * np.sqrt(P) * q**2 / (np.maximum(mu, 1e-300) * r**2)


def local_source_dmu(mu, P, m: Material):
    """d S / d mu at fixed P."""
    mu = np.asarray(mu, dtype=float)
    q = np.maximum(mu - m.mu_s, 0.0)
    r = m.mu_2 - mu
    mus = np.maximum(mu, 1e-300)
    base = m.dmu * m.I_0 * np.sqrt(P) / (mus * r**2)
    return base * (2.0 * q + q**2 * (2.0 / r - 1.0 / mus))


def dynamic_rate(mu, m: Material):
    """``k(mu) = dmu (mu_s - mu) / (mu_2 - mu)``: the signed linear rate of the dynamic form.

    The dynamic form reads ``t_0 dg/dt = A^2 lap g - k(mu) g - b mu g^2 / sqrt(P)``; unlike
    the steady form's c(mu) = |k(mu)| it is smooth through mu = mu_s. Its homogeneous steady
    states are g = 0 and, for mu > mu_s, exactly g_loc.

    >>> m = Material(); mu = np.array([0.5]); P = np.array([3.0])
    >>> g = g_loc(mu, P, m)
    >>> bool(np.allclose(dynamic_rate(mu, m) * g + m.b * mu * g**2 / np.sqrt(P), 0.0))
    True
    """
    mu = np.asarray(mu, dtype=float)
    return m.dmu * (m.mu_s - mu) / (m.mu_2 - mu)


def dynamic_rate_dmu(mu, m: Material):
    """d k / d mu = -dmu^2 / (mu_2 - mu)^2."""
    mu = np.asarray(mu, dtype=float)
    return -m.dmu**2 / (m.mu_2 - mu) ** 2


def cooperativity_length(mu, m: Material):
    """``xi(mu) = A sqrt((mu_2 - mu) / (dmu |mu - mu_s|))`` (infinite at mu = mu_s)."""
    mu = np.asarray(mu, dtype=float)
    with np.errstate(divide="ignore"):
        return m.A * np.sqrt((m.mu_2 - mu) / (m.dmu * np.abs(mu - m.mu_s)))


def inertial_number(mu, m: Material):
    """Inverse of mu(I) = mu_s + dmu I / (I_0 + I): ``I = I_0 (mu - mu_s) / (mu_2 - mu)``, 0
    below mu_s."""
    mu = np.asarray(mu, dtype=float)
    return m.I_0 * np.maximum(mu - m.mu_s, 0.0) / (m.mu_2 - mu)
