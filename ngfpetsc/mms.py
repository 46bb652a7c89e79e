"""Manufactured solutions: exact (v, g) plus the source terms that make them solve the scheme.

Used by the order-of-accuracy and Jacobian tests (``solve(scene, mms=...)``). The manufactured
fields satisfy every boundary condition of the problem exactly (v = 0 on the floor, dg/dn = 0
on all sides) and slip on friction walls, so every term is active: shear flux, floor, gravity,
Coulomb wall traction, non-local diffusion and the local relaxation with mu crossing mu_s::

    v_m = V0 (1 + a sin(pi x / W)) cos(pi z / (2 H))
    g_m = g0 (1 + b cos(pi z / H)) (1 + e cos(2 pi x / W))

Sources (continuous residual of the exact fields, integrated by the midpoint rule)::

    r_v = -div((P/g) grad v) - phi sin(theta),       r_g = -A^2 lap g + c(mu) g - S(mu, P)
    wall: r_w = mu_w P -+ (P/g) dv/dx   at x = 0 / x = W

``form = "dynamic"``: the steady equations of the dynamic form instead (what its time
integration converges to), ``r_g = -A^2 lap g + k(mu) g + b mu g^2 / sqrt(P)`` with the signed
rate k = ``rheology.dynamic_rate``; the sink's singular weight 1 / sqrt(P) is integrated as
its control-volume mean, as the scheme does (``fluidity.dynamic_relaxation``), the rest by the
midpoint rule.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import rheology as rh
from .assembly import Patch
from .grid import G, V, state_from_fields
from .wall_friction import wall_nodes


@dataclass(frozen=True)
class Manufactured:
    W: float
    H: float
    theta: float
    m: rh.Material
    mu_w: float
    V0: float = 1.0
    a: float = 0.5
    b: float = 0.3
    e: float = 0.2
    mu_max: float = 0.55
    form: str = "steady"
    """Which g equation the fields solve: the steady form's, or the dynamic form's steady one."""

    @property
    def g0(self) -> float:
        """Scale of g chosen so that max mu = mu_max (mu then spans (0, mu_max), across mu_s)."""
        x, z = np.meshgrid(np.linspace(0, self.W, 401), np.linspace(0, self.H, 401))
        f = self._fields(x, z, 1.0)
        return float(np.max(np.hypot(f["vx"], f["vz"]) / f["g"]) / self.mu_max)

    def _fields(self, x, z, g0):
        W, H, a, b, e = self.W, self.H, self.a, self.b, self.e
        kx, kz = math.pi / W, math.pi / (2 * H)
        U, Ux, Uxx = 1 + a * np.sin(kx * x), a * kx * np.cos(kx * x), -a * kx**2 * np.sin(kx * x)
        Z, Zz, Zzz = np.cos(kz * z), -kz * np.sin(kz * z), -kz**2 * np.cos(kz * z)
        qz, qx = math.pi / H, 2 * math.pi / W
        Gz, Gzz_, Gzzz = (1 + b * np.cos(qz * z), -b * qz * np.sin(qz * z),
                          -b * qz**2 * np.cos(qz * z))
        Gx, Gxx_, Gxxx = (1 + e * np.cos(qx * x), -e * qx * np.sin(qx * x),
                          -e * qx**2 * np.cos(qx * x))
        V0 = self.V0
        return dict(v=V0 * U * Z, vx=V0 * Ux * Z, vz=V0 * U * Zz, vxx=V0 * Uxx * Z,
                    vzz=V0 * U * Zzz, g=g0 * Gz * Gx, gx=g0 * Gz * Gxx_, gz=g0 * Gzz_ * Gx,
                    lapg=g0 * (Gzzz * Gx + Gz * Gxxx))

    def exact(self, x, z):
        """Exact (v, g) at points (x, z)."""
        f = self._fields(x, z, self.g0)
        return f["v"], f["g"]

    def sources(self, x, z, inv_sqrt_P=None):
        """(r_v, r_g, r_wall) at points (x, z); r_wall is meaningful on x = 0 and x = W.
        ``inv_sqrt_P``: the weight of the dynamic form's sink at each point (default
        1 / sqrt(P) there)."""
        m, th = self.m, self.theta
        f = self._fields(x, z, self.g0)
        pc = rh.pressure_gradient(m.phi, th)
        P = pc * z
        g = f["g"]
        k = P / g
        kx = -P * f["gx"] / g**2
        kz = pc / g - P * f["gz"] / g**2
        div = kx * f["vx"] + kz * f["vz"] + k * (f["vxx"] + f["vzz"])
        r_v = -div - m.phi * math.sin(th)
        mu = np.hypot(f["vx"], f["vz"]) / g
        if self.form == "dynamic":
            w = 1.0 / np.sqrt(P) if inv_sqrt_P is None else inv_sqrt_P
            r_g = -m.A**2 * f["lapg"] + rh.dynamic_rate(mu, m) * g + m.b * mu * g * g * w
        else:
            r_g = -m.A**2 * f["lapg"] + rh.relaxation_rate(mu, m) * g - rh.local_source(mu, P, m)
        side = np.where(np.isclose(x, 0.0), -1.0, 1.0)
        r_w = self.mu_w * P + side * k * f["vx"]
        return r_v, r_g, r_w


def manufactured_source(mf: Manufactured):
    """A problem term subtracting the integrated sources of ``mf`` (no Jacobian entries)."""
    def term(p: Patch, coo=None):
        own = p.own
        x, z = p.grid.x[p.i[own]], p.grid.z[p.j[own]]
        r_v, r_g, _ = mf.sources(x, z, p.inv_sqrt_P_cv[own] if mf.form == "dynamic" else None)
        area = p.area(own)
        p.add_nodal(V, own, -area * r_v)
        p.add_nodal(G, own, -area * r_g)
        wn = wall_nodes(p)                      # friction or frictionless walls (mu_w = 0)
        _, _, r_w = mf.sources(p.grid.x[p.i[wn]], p.grid.z[p.j[wn]])
        p.add_nodal(V, wn, -p.grid.dz * r_w)
    term.__name__ = "manufactured_source"      # its name in the problem's table of terms
    return term


def initial_guess(mf: Manufactured, grid, perturb: float = 0.1):
    """Exact fields times a smooth factor within 1 +- perturb: Newton has real work to do."""
    da = grid.da
    (xs, ys), (xm, ym) = da.getCorners()
    x, z = np.meshgrid(grid.x[xs:xs + xm], grid.z[ys:ys + ym])
    v, g = mf.exact(x, z)
    wobble = 1.0 + perturb * np.cos(np.pi * x / mf.W) * np.cos(np.pi * z / mf.H)
    X = da.createGlobalVec()
    a = X.getArray().reshape(ym, xm, 2)
    a[..., V], a[..., G] = state_from_fields(v * wobble, g / wobble)
    return X
