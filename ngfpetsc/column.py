"""The x-invariant column: heap flow between frictionless walls, on the solver's z grid.

With mu_w = 0 the flow is x-invariant and the momentum balance integrates exactly:
``(P/g) dv/dz = -phi sin(theta) z`` so ``mu = tan(theta)`` everywhere, and the fluidity solves
the *linear* problem ``A^2 g'' = c(tan theta) g - S(tan theta, P(z))`` with g' = 0 at both ends.
This module solves the cell-centred discrete version of that problem directly (tridiagonal) and
integrates v with the same face fluxes as ``ngfpetsc.momentum``. It is the initial guess on the
first (coarsest, shallowest) stage of a solve, and for A = 0 it is g = g_loc: the discrete
Bagnold profile.
"""
from __future__ import annotations

import math

import numpy as np
import scipy.linalg as sla

from . import rheology as rh


class NoFlowError(RuntimeError):
    """Raised when the scene admits no steady flowing state (the message says why)."""


def require_steady_flow(theta: float, m: rh.Material) -> float:
    """tan(theta), or :class:`NoFlowError` when tan(theta) >= mu_2 (no steady state exists)."""
    t = math.tan(theta)
    if t >= m.mu_2:
        raise NoFlowError(f"tan(theta) = {t:.4f} >= mu_2 = {m.mu_2:g}: no steady flow exists, "
                          "the layer accelerates without bound")
    return t


def flowing_depth(z: np.ndarray, v: np.ndarray, H: float) -> float:
    """The depth of the flowing layer of a velocity profile v(z): the first node where v falls
    below 1e-3 of its value at the top node, H if it never does.

    >>> float(flowing_depth(np.array([0.5, 1.5, 2.5]), np.array([1.0, 0.1, 1e-4]), 3.0))
    2.5
    """
    below = v < 1e-3 * v[0]
    return float(z[np.argmax(below)]) if below.any() else float(H)


CENTRE_DRAG_K = 0.331
"""K of the column guess's drag share f = 1 / (1 + K W / z_1) (:func:`centre_drag_factor`),
fitted by ``runs/bench/guess_drag.py`` to the factors whose column has the 2-D centre line's
flowing depth (W = 19 to 142, 8 scenes, mu_w = 0.32, A = 0.48)."""
CENTRE_DRAG_RANGE = (1.15, 5.80)
"""The W / z_1 the fit spans: outside it the law is held at its end values (W = 500, H = 20
has W / z_1 = 25, where f = 0.11 took 105 Newton iterations against 43 with the full drag;
runs/stress/results/matrix.md)."""


def centre_drag_factor(z: np.ndarray, dz: float, H: float, theta: float, m: rh.Material,
                       W: float, mu_w: float) -> float:
    """The share f of the Coulomb wall drag mu_w / W that the column guess of a channel of
    width W carries: ``f = 1 / (1 + K W / z_1)``, z_1 the flowing depth of the column with
    the full drag (:func:`flowing_depth`), K = :data:`CENTRE_DRAG_K`.

    The width-averaged column puts mu_w P on both walls at every depth, so its flowing layer
    is the mean one; the 2-D flow is deeper at the centre than at the walls (the walls' drag
    reaches the centre only partly), and the deeper the wider the channel is compared with z_1.
    The column that matches the centre's flowing depth is the better start: the stress field
    around it then needs no yield surface moved by tens of cells (``docs/numerics.md``, "The
    cold start"). f is 0.71 at W = 19, H = 20 and 0.45 at W = 142, H = 140, 23.7 deg. The
    law is used where it was fitted: W / z_1 is held inside ``CENTRE_DRAG_RANGE``, and walls
    with mu_w >= mu_s (which stick where the material would still flow, mu_w = 1 took 165
    Newton iterations from this guess, 74 from the full drag) keep the full drag.
    """
    if mu_w <= 0.0 or mu_w >= m.mu_s or math.tan(theta) <= m.mu_s:
        return 1.0      # the law is fitted on slipping walls, mu_w < mu_s
    v1, _ = column_profile(z, dz, H, theta, m, wall_drag=mu_w / W)
    if not v1.any():
        return 1.0
    ratio = min(max(W / flowing_depth(z, v1, H), CENTRE_DRAG_RANGE[0]), CENTRE_DRAG_RANGE[1])
    return 1.0 / (1.0 + CENTRE_DRAG_K * ratio)


def column_profile(z: np.ndarray, dz: float, H: float, theta: float, m: rh.Material,
                   wall_drag: float = 0.0):
    """Return (v, g) on cell centres ``z`` for frictionless walls (``wall_drag = 0``).

    With ``wall_drag = mu_w / W`` it returns the width-averaged column of a channel with
    sliding friction walls: the walls carry mu_w P on both sides, so the mean stress ratio is
    ``mu(z) = tan(theta) - mu_w z / W`` (clipped at 0.05); an initial guess with the right
    flowing depth and creeping tail.

    Raises :class:`NoFlowError` for tan(theta) >= mu_2 (no steady state: mu would exceed mu_2)
    and returns zeros for tan(theta) <= mu_s (static: nothing yields).
    """
    t = require_steady_flow(theta, m)
    n = z.size
    if t <= m.mu_s:
        return np.zeros(n), np.zeros(n)
    P = rh.pressure(m.phi, theta, z)
    mu = np.maximum(t - wall_drag * z, 0.05)
    c = rh.relaxation_rate(mu, m)
    S = rh.local_source(mu, P, m)
    if m.A == 0.0:
        g = S / c
    else:
        k = m.A**2 / dz**2
        diag = 2 * k + c
        diag[0] -= k
        diag[-1] -= k
        ab = np.zeros((3, n))
        ab[0, 1:] = -k
        ab[1] = diag
        ab[2, :-1] = -k
        g = sla.solve_banded((1, 1), ab, S)
    v = np.empty(n)
    mu_f = np.maximum(t - wall_drag * (z[:-1] + 0.5 * dz), 0.05)
    v[-1] = mu[-1] * g[-1] * 0.5 * dz                  # floor face: v(H) = 0 at dz/2 below
    incr = mu_f * dz * 0.5 * (g[:-1] + g[1:])          # face j+1/2: v_j - v_{j+1}
    v[:-1] = v[-1] + np.cumsum(incr[::-1])[::-1]
    return v, g
