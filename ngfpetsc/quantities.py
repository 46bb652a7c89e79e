"""Reported quantities of a heap-flow solution (dimensionless, as in the paper).

All functions act on rank-0 numpy arrays ``v[j, i]`` at ``(x[i], z[j])`` (x on the nodes
0..W, z on cell centres (j + 1/2) dz).

* ``Q_star = (1/W) int v dA`` (trapezoid in x, midpoint in z: second order);
  ``Q_prime = Q_star / W^(5/2)``.
* ``v_surf(x) = v(x, 0)``, extrapolated to z = 0 from the two top node rows
  (``1.5 v_0 - 0.5 v_1``, second order); ``v_max = v_surf(W/2)``; ``v_max_prime = v_max / W^1.5``.
* ``h_flow = Q_star / v_max``.
* ``v_wall(z) = v(1, z)`` and ``v_center(z) = v(W/2, z)``, linear interpolation in x.
* ``lambda``: -1 / (least-squares slope of ``ln v_center`` against z) over the fit window
  ``[z_top, min(z_top + LAMBDA_WINDOW, z_floor)]``: z_top is the depth at which the centre-line
  stress ratio first falls below mu_s (the top of the creeping zone, where g_loc = 0), and the
  window is LAMBDA_WINDOW = 5 d long (about 2.5 lambda). z_floor = H - max(3, H/10): the floor
  (v = 0) bends the tail down in the bottom tenth (at least 3 d), which is left out. A window
  of fixed length matters: the tail is not exactly exponential (the local decay length falls
  from 2.05 d just below z_top to 1.4 d 30 d deeper, W = 19, H = 60), so a window reaching
  down to the floor measured mostly the depth of the layer; with the fixed window lambda of
  W = 19, H = 60 is 2.00 +- 0.03 d from 23 to 30 deg (Q* from 0.42 to 28). Windows shorter
  than 1 d give no lambda.
  ``lambda_local_spread`` is the relative spread of the local decay length -1/(d ln v/dz) inside
  the window, a measure of how exponential the tail really is.
"""
from __future__ import annotations

import math

import numpy as np

LAMBDA_WINDOW = 5.0
"""Length (in d) of the fit window of lambda below the top of the creeping zone."""


def interp_x(x: np.ndarray, field: np.ndarray, x0: float) -> np.ndarray:
    """field[:, i] linearly interpolated to x = x0 (a column profile)."""
    i = int(np.clip(np.searchsorted(x, x0) - 1, 0, x.size - 2))
    t = (x0 - x[i]) / (x[i + 1] - x[i])
    return (1.0 - t) * field[:, i] + t * field[:, i + 1]


def surface_profile(v: np.ndarray) -> np.ndarray:
    """v at z = 0: second-order extrapolation from the top two node rows."""
    return 1.5 * v[0] - 0.5 * v[1]


def flow_rate(x: np.ndarray, dz: float, v: np.ndarray) -> float:
    """Q* = (1/W) int v dx dz."""
    W = x[-1] - x[0]
    return float(np.trapz(v.sum(axis=0) * dz, x) / W)


def decay_length(z: np.ndarray, vc: np.ndarray, window: tuple[float, float]) -> dict:
    """Fit ln v = a - z / lambda over ``window``; returns lambda, the window and a spread."""
    lo, hi = window
    sel = (z >= lo) & (z <= hi) & (vc > 0)
    if sel.sum() < 3 or hi - lo < 1.0:
        return {"lambda": None, "lambda_window": [lo, hi], "lambda_points": int(sel.sum()),
                "lambda_local_spread": None}
    zz, lv = z[sel], np.log(vc[sel])
    slope, _ = np.polyfit(zz, lv, 1)
    local = -1.0 / np.gradient(lv, zz)
    lam = -1.0 / slope
    return {"lambda": float(lam), "lambda_window": [float(lo), float(hi)],
            "lambda_points": int(sel.sum()),
            "lambda_local_spread": float((local.max() - local.min()) / abs(lam))}


def power_law_fit(ws, ls) -> dict | None:
    """Least-squares ``l = exp(c) w^p`` (in ln) over the pairs with l given (at least 3): W,
    lambda (the points used), the exponent p, its standard error and c; None with fewer points.

    >>> f = power_law_fit([1.0, 2.0, 4.0], [3.0, 3.0 * 2**0.25, 3.0 * 4**0.25])
    >>> round(f["exponent"], 12), round(math.exp(f["log_prefactor"]), 12)
    (0.25, 3.0)
    """
    pts = [(w, length) for w, length in zip(ws, ls) if length]
    if len(pts) < 3:
        return None
    w, lam = zip(*pts)
    (p, c), cov = np.polyfit(np.log(w), np.log(lam), 1, cov=True)
    return {"W": list(w), "lambda": list(lam), "exponent": float(p),
            "stderr": float(np.sqrt(cov[0, 0])), "log_prefactor": float(c)}


def fixed_power_law_fit(ws, ls, p: float = 0.25) -> dict:
    """Least-squares prefactor of ``l = C w^p`` with p fixed (in ln: the mean of ln l - p ln w)
    and the rms of the residual in ln l."""
    r = np.log(ls) - p * np.log(ws)
    c = float(r.mean())
    return {"exponent": p, "prefactor": math.exp(c), "log_prefactor": c,
            "rms_log_residual": float(np.sqrt(np.mean((r - c) ** 2)))}


def floor_margin_depth(H: float) -> float:
    """The deepest z of any lambda fit, H - max(3 d, 0.1 H): the no-slip floor bends the tail
    above it."""
    return H - max(3.0, 0.1 * H)


def decade_window(z: np.ndarray, v: np.ndarray, first: int, last: int,
                  H: float) -> tuple[float, float] | None:
    """The depths where a decaying profile first falls below 10^-first and 10^-last of its top
    value v[0]: a lambda fit window by velocity decades (the paper's lambda is the decay at
    large depth, 10^-6 to 10^-8). None if it does not reach the second above
    :func:`floor_margin_depth`."""
    below = [np.flatnonzero(v < 10.0**-k * v[0]) for k in (first, last)]
    if not (below[0].size and below[1].size) or z[below[1][0]] > floor_margin_depth(H):
        return None
    return float(z[below[0][0]]), float(z[below[1][0]])


def default_window(z: np.ndarray, mu_center: np.ndarray, mu_s: float,
                   H: float) -> tuple[float, float]:
    """Fit window of lambda (see module docstring)."""
    creeping = np.flatnonzero(mu_center < mu_s)
    z_top = float(z[creeping[0]]) if creeping.size else float(H)
    z_bottom = min(floor_margin_depth(H), z_top + LAMBDA_WINDOW)
    return z_top, max(z_bottom, z_top)


WIDTH_SCALED = {"Q_prime": ("Q_star", 2.5), "v_max_prime": ("v_max", 1.5)}
"""The width-scaled quantities (the paper's Fig. 4): name -> (quantity, power of W / d),
Q' = Q* / W^(5/2), v'_max = v_max / W^(3/2)."""


def summarize(x, z, dz, H, v, mu, mu_s, window=None,
              creeping_tail: bool = True) -> tuple[dict, dict]:
    """Scalars for summary.json and the profiles for fields.h5.

    ``creeping_tail = False`` (the local rheology, which has none: below its cut-off only the
    regularisation's creep is left; a static layer) reports lambda and its fit as None
    instead of fitting it. The one home of the reported scalars' key set: a new quantity is
    an entry here (and a column of ``sweep.COLUMNS`` if sweeps should tabulate it).
    """
    W = float(x[-1] - x[0])
    v_surf = surface_profile(v)
    v_max = float(np.interp(0.5 * W, x, v_surf))
    Q = flow_rate(x, dz, v)
    v_center = interp_x(x, v, 0.5 * W)
    v_wall = interp_x(x, v, 1.0)
    win = (tuple(window) if window is not None
           else default_window(z, interp_x(x, mu, 0.5 * W), mu_s, H))
    out = {
        "Q_star": Q,
        "Q_prime": Q / W**WIDTH_SCALED["Q_prime"][1],
        "v_max": v_max,
        "v_max_prime": v_max / W**WIDTH_SCALED["v_max_prime"][1],
        "h_flow": Q / v_max if v_max > 0 else None,
    }
    fit = decay_length(z, v_center, win)
    out.update(fit if creeping_tail else dict.fromkeys(fit))
    profiles = {"z": z, "v_wall": v_wall, "v_center": v_center, "x": x, "v_surf": v_surf}
    return out, profiles


def wall_state(z, v_wall_node, gap, P, delta: float = 0.0) -> dict:
    """Stick/slip split and complementarity residuals at the nodes of one side wall.

    ``gap`` = mu_w P - tau_w, the unused friction (``wall_friction.unused_friction``: the wall
    law's own traction). Conditions: v >= 0, gap >= 0, v gap = 0, reported relative to the
    pressure P (the traction excess as -gap / P, the product as |v gap| / (P max v)), which
    stays meaningful for mu_w = 0. With the smoothed law of the local rheology (``delta`` > 0)
    a node on the viscous branch (v < delta) counts as sticking.
    """
    stick = v_wall_node <= delta
    scale_t = np.maximum(P, 1e-300)
    v_scale = max(float(np.max(np.abs(v_wall_node))), 1e-300)
    slip_z = z[~stick]
    return {
        "n_stick": int(stick.sum()),
        "n_slip": int((~stick).sum()),
        "stick_from_depth": float(z[stick].min()) if stick.any() else None,
        "slip_to_depth": float(slip_z.max()) if slip_z.size else None,
        "min_v_wall": float(v_wall_node.min()),
        "max_traction_excess": float(np.max(-gap / scale_t)),
        "max_complementarity": float(np.max(np.abs(v_wall_node * gap) / (scale_t * v_scale))),
    }
