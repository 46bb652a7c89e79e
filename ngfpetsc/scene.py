"""Scenes: one experiment described as validated data (a TOML file).

A scene names the geometry, the material, the effects that are switched on, the control and the
solver settings. Only the effects a scene names are built (see ``ngfpetsc.problem``). Every key,
its type, default, admissible range and meaning is in ``SCHEMA``; ``docs/usage.md`` lists them.

Example
-------
>>> s = scene_from_dict({"geometry": {"W": 4, "H": 5, "spacing": 0.5},
...                      "control": {"theta_deg": 28.0}})
>>> s.geometry.dx, s.effects.walls, s.material.A
(0.5, 'friction', 0.48)
>>> scene_from_dict({"geometry": {"W": -1}})
Traceback (most recent call last):
...
ngfpetsc.scene.SceneError: geometry.W: must be > 0 (got -1)
"""
from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from .presets import PRESETS
from .rheology import LAWS, Material
from .wall_laws import KINDS as WALL_KINDS


class SceneError(ValueError):
    """A scene that cannot be run; the message starts with the offending key."""


# ---------------------------------------------------------------------------------------------
# Schema: section -> key -> (type, default, check, description).  ``None`` default = optional.
# ---------------------------------------------------------------------------------------------
def _positive(x):
    return None if x > 0 else f"must be > 0 (got {x:g})"


def _nonnegative(x):
    return None if x >= 0 else f"must be >= 0 (got {x:g})"


def _fraction(x):
    return None if 0 < x <= 1 else f"must be in (0, 1] (got {x:g})"


def _angle(x):
    return None if 0 < x < 90 else f"must be in (0, 90) degrees (got {x:g})"


def _one_of(*names):
    def check(x):
        return None if x in names else f"must be one of {', '.join(map(repr, names))} (got {x!r})"
    return check


def _spacing(x):
    vals = x if isinstance(x, list) else [x]
    if len(vals) not in (1, 2):
        return f"must be a number or a list [dx, dz] (got {x!r})"
    for v in vals:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not v > 0:
            return f"must be > 0 (got {v!r})"
    return None


def _window(x):
    if len(x) != 2 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x):
        return f"must be a list of two depths [z_top, z_bottom] (got {x!r})"
    return None if 0 <= x[0] < x[1] else f"must satisfy 0 <= z_top < z_bottom (got {x!r})"


NUMBER = "number"
SCHEMA: dict[str, dict[str, tuple[Any, Any, Callable | None, str]]] = {
    "geometry": {
        "W": (NUMBER, None, _positive, "channel width between the side walls, in d (required)"),
        "H": (NUMBER, None, _positive,
              "depth of the layer from free surface to floor, in d (required)"),
        "spacing": ("spacing", None, _spacing,
                    "grid spacing in d: a number, or [dx, dz] for anisotropic cells (required)"),
        "symmetry": (str, "auto", _one_of("auto", "none"),
                     "'auto': the scene is mirror-symmetric about x = W/2 (equal walls), so only "
                     "x <= W/2 is solved, with a symmetry line at the centre, on every grid "
                     "whose W/dx is even (the outputs cover the full width); 'none': the full "
                     "width"),
    },
    "material": {
        "mu_s": (NUMBER, 0.3819, _positive, "static yield stress ratio"),
        "mu_2": (NUMBER, 0.6435, _positive, "limiting stress ratio, > mu_s"),
        "I_0": (NUMBER, 0.279, _positive, "rate parameter of the local rheology"),
        "A": (NUMBER, 0.48, _nonnegative, "non-local amplitude (0 = local inertial rheology)"),
        "phi": (NUMBER, 0.62, _fraction, "solid volume fraction"),
    },
    "effects": {
        "rheology": (str, "nonlocal", _one_of(*LAWS),
                     "'nonlocal' (NGF, steady form) or 'local' (mu(I): A = 0)"),
        "form": (str, "steady", _one_of("steady", "dynamic"),
                 "fluidity law: 'steady' (g = g_loc + xi^2 lap g) or 'dynamic' (t_0 dg/dt = "
                 "A^2 lap g - k(mu) g - b mu g^2 / sqrt(P), integrated by PETSc TS from the "
                 "steady-form solution)"),
        "local_eps": (NUMBER, 1e-4, _nonnegative,
                      "local rheology: smoothing of (mu - mu_s)_+ (static zones creep like "
                      "eps^2, results change like eps^2; 0 = the exact law, which needs g > 0 "
                      "everywhere, e.g. frictionless walls)"),
        "t0": (NUMBER, 1.0, _positive, "time scale t_0 of the dynamic form (results do not "
               "depend on it)"),
        "t_end": (NUMBER, 1000.0, _positive, "dynamic form: integrate to t_end * t_0"),
        "walls": (str, "friction", _one_of(*WALL_KINDS),
                  "side-wall law: Coulomb 'friction' (SNESVI), 'frictionless', or 'no_slip'"),
        "mu_w": (NUMBER, None, _nonnegative,
                 "wall friction coefficient for walls = 'friction' (default 0.32, the paper's "
                 "fit); not allowed with the other wall laws; with wall_law = "
                 "'rate_dependent' the static value mu_w0"),
        "wall_law": (str, "constant", _one_of("constant", "rate_dependent"),
                     "friction walls: 'constant' mu_w (the paper's), or 'rate_dependent' "
                     "mu_w(v) = mu_w + (mu_w1 - mu_w) v / (v + v_w0) of the slip velocity v "
                     "(docs/model.md)"),
        "mu_w1": (NUMBER, None, _nonnegative,
                  "wall_law = 'rate_dependent': the friction coefficient at fast slip (v >> v_w0)"),
        "v_w0": (NUMBER, None, _positive,
                 "wall_law = 'rate_dependent': the slip velocity scale, in sqrt(G d)"),
    },
    "control": {
        "theta_deg": (NUMBER, None, _angle,
                      "inclination of the free surface in degrees (this or Q_star is required)"),
        "Q_star": (NUMBER, None, _positive,
                   "target flow rate Q* = Q / (W d sqrt(G d)): the solver finds theta (flow-rate "
                   "control; not together with theta_deg)"),
    },
    "solver": {
        "preset": (str, "mg", lambda x: _one_of(*PRESETS)(x),
                   "named PETSc option set (ngfpetsc.presets.PRESETS)"),
        "options": (dict, {}, None,
                    "raw PETSc options, key without the leading '-' (they win over the preset)"),
        "pointwise_rtol": (NUMBER, 1e-9, _positive,
                           "convergence: max over rows of |F_i| / (sum of |terms| in row i)"),
        "max_it": (int, 300, _positive, "Newton iterations allowed per solve (all phases)"),
        "globalization": (str, "auto", _one_of("auto", "newton", "ptc"),
                          "'newton': Newton with the row-scaled merit line search; 'ptc': "
                          "pseudo-transient continuation; 'auto': newton, then ptc if it fails"),
        "continuation": (str, "auto", _one_of("auto", "none"),
                         "'auto': if the direct solve fails, continue in theta from a steeper "
                         "angle"),
        "complementarity": (str, "auto", _one_of("auto", "vi", "semismooth"),
                            "friction walls: 'vi' = SNESVI (vinewtonrsls, bound v_wall >= 0); "
                            "'semismooth' = min(c ell, R) rows with newtonls (fixed sparsity: "
                            "the factorisation's symbolic phase is reused); 'auto' = semismooth"),
        "depth_continuation": (str, "auto", _one_of("auto", "always", "none"),
                               "'auto': when the width-averaged column says the flow is confined "
                               "to the top of a deep layer (H >= 2.5 H_1, H_1 = max(20 d, twice "
                               "the depth where the column velocity falls to 1e-3 of the surface "
                               "value)), layers H_1, 2 H_1, ... are solved first, the creeping "
                               "tail extended each time; 'always': from 20 d for any H > 20 d"),
        "iterates": (str, "auto", _one_of("auto", "physical", "extended"),
                     "'physical': Newton steps are shortened to keep mu < mu_2 (and g > 0); "
                     "'extended': iterates may cross mu_2 (pole-free fluidity rows); 'auto': "
                     "extended for no-slip walls, else physical"),
        "source_sqrt_P": (str, "cell_mean", _one_of("cell_mean", "node"),
                          "non-local steady law: sqrt(P) of the source S(mu, P) as its exact "
                          "control-volume mean (second order; reached from the 'node' solution "
                          "on the scene's grid) or at the node (order 3/2 from the free surface)"),
        "stress_ratio": (str, "face", _one_of("face", "node"),
                         "mu at a node: 'face' = the mean of its faces' stress ratios "
                         "(v_b - v_a) / (h gbar), consistent with the momentum flux; 'node' = "
                         "|grad v| / g with the nodal gradient (the scheme of earlier versions)"),
        "wall_stress_ratio": (str, "traction",
                              _one_of("traction", "one_sided", "traction_centroid"),
                              "with the 'face' stress ratio, mu_x at a wall node: 'traction' "
                              "= the wall's traction over the pressure where the wall law "
                              "fixes it (mu_w where the wall slides, 0 on frictionless "
                              "walls), else the one-sided difference; 'one_sided' = the "
                              "one-sided difference everywhere (the scheme before it); "
                              "'traction_centroid' = 'traction' with each wall node's half "
                              "cell evaluating the law at its centroid (measured, not the "
                              "default: docs/numerics.md)"),
        "initial_guess": (str, "column", _one_of("column", "uniform", "zero_velocity"),
                          "start of a cold solve: the x-invariant 'column' (default), or, to "
                          "test robustness, 'uniform' (v and g at the column's means) or "
                          "'zero_velocity' (v = 0, the column's g)"),
        "error_estimate": (bool, False, None,
                           "also solve the grids of spacing 2h and 4h and report a Richardson "
                           "estimate (grid-convergence index) of each quantity's grid error "
                           "(the --error-estimate option)"),
        "initial": (str, None, None,
                    "an earlier run's output directory (same W and H): its fields start this "
                    "solve, interpolated if the spacing differs; a dynamic run continues its "
                    "time integration (the --initial DIR option; relative to the current "
                    "directory)"),
        "grid_sequence": (str, "auto", _one_of("auto", "none"),
                          "'auto': solve on coarser grids (up to 1 d) first and interpolate"),
    },
    "sweep": {
        "key": (str, None, None, "the dotted scene key to sweep, e.g. 'control.theta_deg'"),
        "values": (list, None, None, "the values of sweep.key, one table row each"),
        "ranks_per_point": (int, None, _positive,
                            "MPI ranks that solve one point: N ranks run N / ranks_per_point "
                            "points at a time, each group a block of the values in order "
                            "(default: every rank on each point)"),
    },
    "fit": {
        "parameters": (list, None, None,
                       "calibration (``ngfpetsc fit``): the numeric [material] and [effects] "
                       "keys to fit, e.g. [\"effects.mu_w\", \"material.A\"]"),
        "data": ("paths", None, None,
                 "calibration: CSV file(s) of measurements, relative to the scene file; the "
                 "columns say what was measured (theta_deg,Q_star | theta_deg,z,v_wall | "
                 "theta_deg,x,v_surf, each with an optional sigma); docs/calibration.md"),
        "start": (dict, {}, None,
                  "calibration: starting value per parameter (default: the scene's value)"),
        "bounds": (dict, {}, None,
                   "calibration: [lower, upper] per parameter (default: the key's own range)"),
        "weights": (dict, {}, None,
                    "calibration: weight per data kind (Q_star, v_wall, v_surf; default 1)"),
        "ranks_per_angle": (int, None, _positive,
                            "calibration: MPI ranks per forward solve; N ranks solve N / k data "
                            "angles at a time, each group a block of the angles in order "
                            "(default: every rank on each angle)"),
        "misfit_rtol": (NUMBER, 1e-6, _positive,
                        "calibration: stop when an iteration lowers the misfit by less than "
                        "this fraction of it (at a noisy optimum the forward map's stick/slip "
                        "kinks keep the gradient from vanishing); TAO's own tests also apply"),
    },
    "output": {
        "dir": (str, None, None,
                "output directory (the --out option wins); default results/<scene>"),
        "fields": (bool, True, None, "write fields.h5 (x, z, v, g, mu and profiles)"),
        "xdmf": (bool, True, None, "write fields.xdmf + fields_mesh.h5 for ParaView"),
        "plot": (bool, True, None, "write flow.png"),
        "lambda_window": (list, None, _window,
                          "depth window [z_top, z_bottom] of the lambda fit (default: see docs)"),
    },
}

REQUIRED = {("geometry", "W"), ("geometry", "H"), ("geometry", "spacing")}


# ---------------------------------------------------------------------------------------------
# Typed view of a validated scene
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Geometry:
    W: float
    H: float
    dx: float
    dz: float
    symmetry: str = "auto"


@dataclass(frozen=True)
class Effects:
    rheology: str
    form: str
    walls: str
    mu_w: float
    t0: float = 1.0
    t_end: float = 1000.0
    local_eps: float = 1e-4
    wall_law: str = "constant"
    mu_w1: float | None = None
    v_w0: float | None = None


@dataclass(frozen=True)
class Scene:
    """A validated scene. ``data`` is the complete dict (defaults filled) as it will be run."""

    name: str
    geometry: Geometry
    material: Material
    effects: Effects
    theta_deg: float | None       # None under flow-rate control until theta is found
    Q_star: float | None          # target of flow-rate control, else None
    solver: dict
    output: dict
    data: dict = field(repr=False)

    @property
    def theta(self) -> float:
        if self.theta_deg is None:
            raise SceneError("control.theta_deg: not known yet (flow-rate control finds it)")
        return math.radians(self.theta_deg)

    def replace(self, **changes) -> "Scene":
        """A new scene with dotted keys changed, e.g. ``replace(**{"effects.mu_w": 0.0})``;
        a value of None removes the key."""
        d = copy.deepcopy(self.data)
        for key, value in changes.items():
            section, name = key.split(".")
            if value is None:
                d.get(section, {}).pop(name, None)
            else:
                d.setdefault(section, {})[name] = value
        return scene_from_dict(d, name=self.name)

    def at_angle(self, theta_deg: float) -> "Scene":
        """The same scene under angle control at ``theta_deg`` (drops a Q_star target)."""
        return self.replace(**{"control.Q_star": None, "control.theta_deg": theta_deg})


def _check_type(where, kind, value):
    if kind == NUMBER:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        expected = "a number"
    elif kind == "spacing":
        ok = isinstance(value, (int, float, list)) and not isinstance(value, bool)
        expected = "a number or a list"
    elif kind is int:
        ok = isinstance(value, int) and not isinstance(value, bool)
        expected = "an integer"
    elif kind == "paths":
        ok = isinstance(value, str) or (isinstance(value, list) and bool(value)
                                        and all(isinstance(v, str) for v in value))
        expected = "a file name or a list of file names"
    else:
        ok = isinstance(value, kind)
        expected = {str: "a string", bool: "true or false", dict: "a table", list: "a list"}[kind]
    if not ok:
        raise SceneError(f"{where}: must be {expected} (got {value!r})")
    if kind == NUMBER and not math.isfinite(value):
        raise SceneError(f"{where}: must be finite (got {value!r})")


def value_range(key: str) -> tuple[float, float]:
    """The range a numeric scene key ``section.name`` admits, from its schema check:
    (1e-12, inf) for "> 0", (0, inf) for ">= 0", (0, 1) for a fraction, else unbounded
    (what ``ngfpetsc fit`` bounds a parameter by, and where its finite differences stop)."""
    section, name = key.split(".")
    check = SCHEMA[section][name][2]
    if check is None:
        return -math.inf, math.inf
    upper = 1.0 if check(2.0) else math.inf
    if check(0.0):
        return 1e-12, upper
    if check(-1.0):
        return 0.0, upper
    return -math.inf, math.inf


FIT_SECTIONS = ("material", "effects")
"""Sections whose numeric keys ``ngfpetsc fit`` may fit (the physics, not grid or control)."""


def _check_fit(fit: dict, data: dict) -> None:
    """The [fit] table: parameters that are numeric physics keys, their starts and bounds,
    data files named, no angle control (the data's angles are the solves), no sweep."""
    if "parameters" not in fit or "data" not in fit:
        raise SceneError("fit: needs both fit.parameters and fit.data")
    params = fit["parameters"]
    if not params:
        raise SceneError("fit.parameters: must not be empty")
    for key in params:
        parts = key.split(".") if isinstance(key, str) else []
        if len(parts) != 2 or parts[0] not in FIT_SECTIONS or parts[1] not in SCHEMA[parts[0]] \
                or SCHEMA[parts[0]][parts[1]][0] != NUMBER:
            raise SceneError(f"fit.parameters: {key!r} is not a numeric key of "
                             f"[{'] or ['.join(FIT_SECTIONS)}] (e.g. 'effects.mu_w', 'material.A')")
    if len(set(params)) != len(params):
        raise SceneError("fit.parameters: a key is listed twice")
    for table in ("start", "bounds"):
        for key, value in fit[table].items():
            where = f"fit.{table}.{key}"
            if key not in params:
                raise SceneError(f"{where}: not one of fit.parameters")
            if table == "start":
                _check_type(where, NUMBER, value)
            elif not (isinstance(value, list) and len(value) == 2 and all(
                    isinstance(b, (int, float)) and not isinstance(b, bool) for b in value)
                    and value[0] < value[1]):
                raise SceneError(f"{where}: must be [lower, upper] with lower < upper "
                                 f"(got {value!r})")
    for kind, value in fit["weights"].items():
        if kind not in ("Q_star", "v_wall", "v_surf"):
            raise SceneError(f"fit.weights.{kind}: unknown data kind (Q_star, v_wall, v_surf)")
        _check_type(f"fit.weights.{kind}", NUMBER, value)
        if value <= 0:
            raise SceneError(f"fit.weights.{kind}: must be > 0 (got {value!r})")
    if data["control"]:
        raise SceneError("control: a scene with a [fit] table takes its angles from the data "
                         "(fit.data's theta_deg column): leave [control] out")
    if data["sweep"]:
        raise SceneError("sweep: a scene with a [fit] table cannot also be a sweep")


def scene_from_dict(raw: dict, name: str = "scene") -> Scene:
    """Validate ``raw`` against ``SCHEMA``, fill defaults, and return a :class:`Scene`.

    Raises :class:`SceneError` whose message starts with the dotted key at fault.
    """
    data = _validated_keys(raw)
    if not raw.get("fit"):
        data["fit"] = {}
    if data["fit"]:
        _check_fit(data["fit"], data)
    elif ("theta_deg" in data["control"]) == ("Q_star" in data["control"]):
        raise SceneError("control.theta_deg: give exactly one of control.theta_deg (angle "
                         "control) and control.Q_star (flow-rate control)"
                         + (", not both" if "theta_deg" in data["control"] else ""))
    _check_material_and_effects(data, raw)
    dx, dz = _checked_spacing(data["geometry"])
    _check_solver_sweep_output(data)
    return _scene_record(data, name, dx, dz)


def _validated_keys(raw) -> dict[str, dict]:
    """Every section and key of ``raw`` checked against ``SCHEMA`` (type and value rule, one
    key at a time), with the defaults filled in."""
    if not isinstance(raw, dict):
        raise SceneError("scene: must be a table")
    for section in raw:
        if section not in SCHEMA:
            raise SceneError(f"{section}: unknown section (known: {', '.join(SCHEMA)})")
        if not isinstance(raw[section], dict):
            raise SceneError(f"{section}: must be a table")
    data: dict[str, dict] = {}
    for section, keys in SCHEMA.items():
        given = raw.get(section, {})
        for key in given:
            if key not in keys:
                raise SceneError(f"{section}.{key}: unknown key (known in [{section}]: "
                                 f"{', '.join(keys)})")
        out = {}
        for key, (kind, default, check, _doc) in keys.items():
            where = f"{section}.{key}"
            if key in given:
                value = given[key]
                _check_type(where, kind, value)
                if check is not None:
                    msg = check(value)
                    if msg:
                        raise SceneError(f"{where}: {msg}")
                out[key] = copy.deepcopy(value)
            elif (section, key) in REQUIRED:
                raise SceneError(f"{where}: required key is missing")
            elif default is not None:
                out[key] = copy.deepcopy(default)
        data[section] = out
    return data


def _check_material_and_effects(data: dict, raw: dict) -> None:
    """The rules between material and effects keys: mu_2 > mu_s, A = 0 for the local law,
    mu_w and the rate-dependent wall law only where the wall kind takes a friction
    coefficient (``wall_laws``). Fills A = 0 and the default mu_w in place."""
    m, e = data["material"], data["effects"]
    if not m["mu_2"] > m["mu_s"]:
        raise SceneError(f"material.mu_2: must be > material.mu_s (got mu_2 = {m['mu_2']:g}, "
                         f"mu_s = {m['mu_s']:g})")
    if e["rheology"] == "local":
        if "A" in raw.get("material", {}) and m["A"] != 0:
            raise SceneError("material.A: must be 0 with effects.rheology = 'local' "
                             f"(got {m['A']:g})")
        m["A"] = 0.0
    frictional = WALL_KINDS[e["walls"]].takes_friction_coefficient
    if frictional:
        e.setdefault("mu_w", 0.32)
    elif "mu_w" in e:
        raise SceneError(f"effects.mu_w: only allowed with effects.walls = 'friction' "
                         f"(walls = {e['walls']!r})")
    rate = e["wall_law"] == "rate_dependent"
    if rate and not frictional:
        raise SceneError(f"effects.wall_law: 'rate_dependent' needs effects.walls = 'friction' "
                         f"(walls = {e['walls']!r})")
    for key in ("mu_w1", "v_w0"):
        if rate and key not in e:
            raise SceneError(f"effects.{key}: required with effects.wall_law = 'rate_dependent'")
        if not rate and key in e:
            raise SceneError(f"effects.{key}: only with effects.wall_law = 'rate_dependent'")


def _checked_spacing(g: dict) -> tuple[float, float]:
    """(dx, dz) of ``geometry.spacing``, which must divide W and H into at least 4 whole
    intervals each."""
    sp = g["spacing"] if isinstance(g["spacing"], list) else [g["spacing"]]
    dx, dz = float(sp[0]), float(sp[-1])
    for key, length, h, what in (("W", g["W"], dx, "dx"), ("H", g["H"], dz, "dz")):
        n = length / h
        if abs(n - round(n)) > 1e-9 * max(1.0, n):
            raise SceneError(f"geometry.spacing: {what} = {h:g} must divide geometry.{key} = "
                             f"{length:g} into a whole number of intervals")
    if round(g["W"] / dx) < 4:
        raise SceneError(f"geometry.spacing: need at least 4 intervals across W (got W/dx = "
                         f"{g['W'] / dx:g})")
    if round(g["H"] / dz) < 4:
        raise SceneError(f"geometry.spacing: need at least 4 cells over H (got H/dz = "
                         f"{g['H'] / dz:g})")
    return dx, dz


def _check_solver_sweep_output(data: dict) -> None:
    """solver.options values are scalars; a sweep names a scene key and values; the lambda
    window lies above the floor."""
    for key, value in data["solver"]["options"].items():
        if not isinstance(value, (str, int, float, bool)):
            raise SceneError(f"solver.options.{key}: must be a string, number or boolean")
    sw = data["sweep"]
    if sw:
        if "key" not in sw or "values" not in sw:
            raise SceneError("sweep: needs both sweep.key and sweep.values")
        parts = sw["key"].split(".")
        if len(parts) != 2 or parts[0] not in SCHEMA or parts[0] == "sweep" \
                or parts[1] not in SCHEMA[parts[0]]:
            raise SceneError(f"sweep.key: {sw['key']!r} is not a scene key (section.key)")
        if not sw["values"]:
            raise SceneError("sweep.values: must not be empty")
    win = data["output"].get("lambda_window")
    H = data["geometry"]["H"]
    if win is not None and win[1] > H:
        raise SceneError(f"output.lambda_window: z_bottom = {win[1]:g} lies below the floor "
                         f"H = {H:g}")


def _scene_record(data: dict, name: str, dx: float, dz: float) -> Scene:
    """The frozen :class:`Scene` of validated ``data``."""
    g, m, e, ctl = data["geometry"], data["material"], data["effects"], data["control"]
    return Scene(
        name=name,
        geometry=Geometry(W=float(g["W"]), H=float(g["H"]), dx=dx, dz=dz,
                          symmetry=g["symmetry"]),
        material=Material(**{k: float(v) for k, v in m.items()}),
        effects=Effects(rheology=e["rheology"], form=e["form"], walls=e["walls"],
                        mu_w=float(e.get("mu_w", 0.0)), t0=float(e["t0"]),
                        t_end=float(e["t_end"]), local_eps=float(e["local_eps"]),
                        wall_law=e["wall_law"],
                        mu_w1=float(e["mu_w1"]) if "mu_w1" in e else None,
                        v_w0=float(e["v_w0"]) if "v_w0" in e else None),
        theta_deg=float(ctl["theta_deg"]) if "theta_deg" in ctl else None,
        Q_star=float(ctl["Q_star"]) if "Q_star" in ctl else None,
        solver=data["solver"],
        output=data["output"],
        data=data,
    )


def parse_value(text: str):
    """Parse a ``--set`` value as a TOML value; a bare word is taken as a string.

    >>> parse_value("26.1"), parse_value("no_slip"), parse_value("[0.5, 0.25]")
    (26.1, 'no_slip', [0.5, 0.25])
    """
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def apply_overrides(raw: dict, assignments: list[str]) -> dict:
    """Apply ``section.key=value`` assignments (the ``--set`` option) to a raw scene dict.

    An empty value removes the key (``--set effects.mu_w=`` before switching to no-slip walls).
    """
    raw = copy.deepcopy(raw)
    for item in assignments:
        if "=" not in item:
            raise SceneError(f"--set {item}: expected section.key=value")
        path, text = item.split("=", 1)
        parts = path.strip().split(".")
        if len(parts) < 2 or not all(parts):
            raise SceneError(f"--set {item}: the key must be section.key (e.g. control.theta_deg)")
        node = raw
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise SceneError(f"{path}: {p} is not a table")
        if text.strip() == "":
            node.pop(parts[-1], None)
        else:
            node[parts[-1]] = parse_value(text.strip())
    return raw


def to_toml(data: dict) -> str:
    """A scene's data (``Scene.data``) as TOML text that ``tomllib`` reads back to the same
    dict: top-level tables of scalars and lists, nested tables (``solver.options``) as
    dotted headers; None values are left out (TOML has no null).

    >>> text = to_toml({"geometry": {"W": 19.0, "spacing": [0.5, 0.5]},
    ...                 "solver": {"preset": "mg", "options": {"ksp_rtol": 1e-6}}})
    >>> print(text)
    [geometry]
    W = 19.0
    spacing = [0.5, 0.5]
    <BLANKLINE>
    [solver]
    preset = "mg"
    <BLANKLINE>
    [solver.options]
    ksp_rtol = 1e-06
    <BLANKLINE>
    >>> tomllib.loads(text)["solver"]["options"]
    {'ksp_rtol': 1e-06}
    """
    import json

    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (int, float)):
            return repr(v)
        if isinstance(v, str):
            return json.dumps(v)            # a TOML basic string is a JSON string
        if isinstance(v, (list, tuple)):
            return "[" + ", ".join(value(x) for x in v) + "]"
        raise TypeError(f"to_toml: cannot write {type(v).__name__}")

    def table(name, d, lines):
        lines.append(f"[{name}]")
        nested = []
        for k, v in d.items():
            if isinstance(v, dict):
                nested.append((k, v))
            elif v is not None:
                lines.append(f"{k} = {value(v)}")
        lines.append("")
        for k, v in nested:
            table(f"{name}.{k}", v, lines)

    lines: list[str] = []
    for name, d in data.items():
        if isinstance(d, dict) and d:
            table(name, d, lines)
    return "\n".join(lines)


def load_scene(path: str | Path, overrides: list[str] | None = None) -> Scene:
    """Read, override and validate a TOML scene file."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise SceneError(f"{path}: cannot read scene file ({exc.strerror})") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise SceneError(f"{path}: malformed TOML: {exc}") from None
    return scene_from_dict(apply_overrides(raw, overrides or []), name=path.stem)
