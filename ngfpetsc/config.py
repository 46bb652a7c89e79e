"""The solver configuration of one solve: read once, in one direction, then frozen.

Precedence (lowest first): the code default < the scene's ``solver.*`` key (where the option
has one) < the command line / PETSC_OPTIONS (``-ngf_<name>``). :func:`read` is the only place
that looks at ngfpetsc's own options; everything downstream receives the :class:`SolverConfig`
it returns. ``-help`` (:func:`help_text`) is printed from the same table, so the defaults it
shows are the ones the code uses.

PETSc's own options (``-snes_*``, ``-ksp_*``, ``-pc_*``) are not part of this: they are layered
by ``ngfpetsc.options.OptionsScope`` and read by PETSc itself.
"""
from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from .pseudo_transient import DEEP_TAIL_RULE


class OptionError(ValueError):
    """A PETSc option with a value ngfpetsc cannot use (the message names it)."""


@dataclass(frozen=True)
class Option:
    """One ``-ngf_<name>`` option: its type, default, choices and help line.

    ``scene_key``: the ``solver.*`` key that sets it in a scene (its default is then the
    scene schema's, ``ngfpetsc.scene.SCHEMA``)."""
    name: str
    kind: type
    help: str
    default: Any = None
    scene_key: str | None = None
    choices: tuple = ()
    shown_default: str | None = None     # for -help, where the default depends on the law
    bounds: tuple | None = None
    """(low, high): a value must lie in the closed interval (None: no bound on that side)."""


OPTIONS: tuple[Option, ...] = (
    Option("pointwise_rtol", float, "converged when max_i |F_i| / (sum |terms of row i|) is below",
           scene_key="pointwise_rtol"),
    Option("intermediate_rtol", float, "the same, for a stage that only starts the next one "
           "(coarser grid, shallower layer, nodal sqrt(P)); never below pointwise_rtol", 3e-3),
    Option("max_it", int, "Newton iterations allowed per solve, all phases (also -snes_max_it)",
           scene_key="max_it"),
    Option("globalization", str, "merit line search Newton, pseudo-transient, or both",
           scene_key="globalization", choices=("auto", "newton", "ptc")),
    Option("ptc_dtau0", float, "first pseudo-time step, in units of the Jacobian diagonal",
           shown_default="10; local law 0.1"),
    Option("ptc_power", float, "SER exponent: dtau grows like (residual ratio)^power", 2.0),
    Option("ptc_max_growth", float, "largest factor by which SER lengthens dtau in one step",
           None, bounds=(1.0, None), shown_default="none: uncapped"),
    Option("ptc_late_dtau", float, "from this dtau on, SER's growth per step is capped at "
           "-ngf_ptc_late_max_growth instead (uncapped without it)", None, bounds=(0.0, None),
           shown_default="none: never"),
    Option("ptc_late_max_growth", float, "SER's cap from -ngf_ptc_late_dtau on", None,
           bounds=(1.0, None), shown_default="none: uncapped"),
    Option("ptc_late_min_growth", float, "the smallest factor by which SER lengthens dtau in "
           "one step from -ngf_ptc_late_dtau on (the deep-tail rule's 300 where it applies), "
           "also after a step that raised the residual", None, bounds=(1.0, None),
           shown_default="none: SER's own factor"),
    Option("ptc_linear_step_dtau", float, "from this dtau on, a pseudo-transient phase moves "
           "the nodes where its step lowers ln g linearly in (v, g), as -ngf_fluidity_step "
           "linear does in Newton phases", None, bounds=(0.0, None),
           shown_default="none: never"),
    Option("warm_ptc_dtau0", float,
           "first pseudo-time step of a warm start (sweeps, flow-rate control) from pointwise "
           "error 1e-2 or more; a closer start's is longer in proportion", 1000.0),
    Option("linesearch", str, "pre-check backtracking: Armijo on the row-scaled or the plain "
           "norm (merit), the row-scaled alone (scaled), none (PETSc's own)", "merit",
           choices=("merit", "scaled", "none")),
    Option("fluidity_step", str, "how a Newton phase's step moves a node where it lowers ln g: "
           "linearly in (v, g), the step of the physical fields (linear), or in (ell, ln g) like "
           "every other node (log); pseudo-transient phases step in (ell, ln g) (but see "
           "-ngf_ptc_linear_step_dtau)",
           "linear", choices=("linear", "log")),
    Option("final_step_safety", float, "a Newton step from a pointwise error e within "
           "reach of its stage's tolerance tol (newton.FINAL_STEP_WINDOW) takes its Krylov "
           "tolerance as min(ksp_rtol, this x tol / e); 0: ksp_rtol on every step", 0.1,
           bounds=(0.0, 1.0)),
    Option("complementarity", str, "friction walls' stick/slip complementarity: SNESVI (vi), "
           "the rows min(c ell, R) (semismooth), or semismooth with a SNESVI fallback (auto)",
           scene_key="complementarity", choices=("auto", "vi", "semismooth")),
    Option("iterates", str, "what a trial point must satisfy: g > 0 and mu < mu_2 (physical), "
           "g > 0 alone (extended), or by the wall kind (auto: extended for no-slip walls)",
           scene_key="iterates", choices=("auto", "physical", "extended")),
    Option("eliminate_g", bool, "local law: put g on the root of its row after every step",
           True),
    Option("precheck_monitor", bool,
           "print the step lengths chosen by the pre-check (domain, merit)", False),
    Option("second_order_start", str, "what the second-order equations of the scene's grid "
           "start from: the coarser grid's nodal solution interpolated (interpolated), or the "
           "nodal solution on the scene's grid itself, one stage more (nodal); a cold start on "
           "the scene's grid always takes the nodal stage first", "interpolated",
           choices=("interpolated", "nodal")),
    Option("replicated_start", bool, "a cold first stage that starts finer ones and has few "
           "points (solver.REPLICATED_POINTS) runs whole on every rank, so that its Newton path "
           "is the one-rank path whatever the rank count (slower where the ranks share cores); "
           "0: on the ranks together", False),
    Option("continuation", str, "continuation in theta when a direct solve fails",
           scene_key="continuation", choices=("auto", "none")),
    Option("depth_continuation", str, "solve shallower layers first (auto: deep static bulk)",
           scene_key="depth_continuation", choices=("auto", "always", "none")),
    Option("grid_sequence", str, "solve coarser grids first and interpolate",
           scene_key="grid_sequence", choices=("auto", "none")),
    Option("initial_guess", str, "a cold start's guess: the column, or the deliberately poor "
           "starts of the robustness study", scene_key="initial_guess",
           choices=("column", "uniform", "zero_velocity")),
    Option("guess_drag", float, "a cold start's column guess carries this fraction of the "
           "Coulomb wall drag mu_w / W (friction walls)", None, bounds=(0.0, None),
           shown_default="the centre's share, column.centre_drag_factor"),
    Option("guess_floor", float, "the column guess's g is floored at this fraction of its "
           "maximum (its creeping tail below)", 1e-12, bounds=(1e-200, 1.0)),
    Option("deep_tail_rule", bool, "a cold start from the centre-drag column guess on "
           "friction walls (non-local law) whose tail reaches the guess's floor takes the "
           "pseudo-time rule pseudo_transient.DEEP_TAIL_RULE (SER power 3, growth capped at 4, "
           "at 16 from dtau 300, the linear fluidity step from dtau 3000, the guess floored at "
           "1e-24); 0: the options above everywhere (the default when one of the options it "
           "replaces is given)", True,
           shown_default="1 unless one of -ngf_ptc_power, -ngf_ptc_max_growth, "
           "-ngf_ptc_late_dtau, -ngf_ptc_late_max_growth, -ngf_ptc_linear_step_dtau, "
           "-ngf_guess_floor is given"),
    Option("start_perturbation", float, "multiply a cold start's state by 1 + this times a "
           "fixed pseudo-random number in [-1, 1] per unknown (a test of how the Newton path "
           "depends on roundoff)", 0.0, bounds=(-1e-2, 1e-2)),
    Option("quiet", bool, "do not print the Newton progress lines", False),
    Option("skip_size_check", bool,
           "run even when the memory estimate exceeds this machine's memory", False),
    Option("allow_unused", bool, "end with status 0 even when a PETSc option given was never "
           "read (a misspelling, or an option of a path this run did not take)", False),
)
BY_NAME = {o.name: o for o in OPTIONS}
DEEP_TAIL_OPTIONS = tuple(DEEP_TAIL_RULE)
"""The options whose values ``-ngf_deep_tail_rule`` replaces where it applies
(``pseudo_transient.DEEP_TAIL_RULE``'s keys): given on the command line, they switch it off
unless it is given too."""


@dataclass(frozen=True)
class SolverConfig:
    """ngfpetsc's solver knobs for one solve, one field per entry of :data:`OPTIONS` (their
    meaning and defaults are there). Built by :func:`read`.

    ``ptc_dtau0`` None: the default of the law being solved (10; 0.1 for the local law with g
    eliminated, ``ngfpetsc.newton.LOCAL_PTC_DTAU0``)."""
    pointwise_rtol: float
    intermediate_rtol: float
    max_it: int
    globalization: str
    ptc_dtau0: float | None
    ptc_power: float
    ptc_max_growth: float | None
    ptc_late_dtau: float | None
    ptc_late_max_growth: float | None
    ptc_late_min_growth: float | None
    ptc_linear_step_dtau: float | None
    warm_ptc_dtau0: float
    linesearch: str
    fluidity_step: str
    final_step_safety: float
    complementarity: str
    iterates: str
    eliminate_g: bool
    precheck_monitor: bool
    second_order_start: str
    replicated_start: bool
    continuation: str
    depth_continuation: str
    grid_sequence: str
    initial_guess: str
    guess_drag: float | None
    guess_floor: float
    deep_tail_rule: bool
    start_perturbation: float
    quiet: bool
    skip_size_check: bool
    allow_unused: bool


def _default(o: Option):
    if o.scene_key is None:
        return o.default
    from .scene import SCHEMA
    return SCHEMA["solver"][o.scene_key][1]


def read(scene_solver: dict | None = None) -> SolverConfig:
    """The configuration: code defaults < ``scene_solver`` (a scene's ``solver`` section) <
    ``-ngf_*`` options. Raises :class:`OptionError` for a value outside an option's choices."""
    from petsc4py import PETSc
    opts = PETSc.Options()
    getter = {float: opts.getReal, int: opts.getInt, str: opts.getString, bool: opts.getBool}
    values = {}
    for o in OPTIONS:
        value = _default(o)
        if o.scene_key is not None and scene_solver is not None and o.scene_key in scene_solver:
            value = scene_solver[o.scene_key]
        if opts.hasName("ngf_" + o.name):
            try:
                value = getter[o.kind]("ngf_" + o.name)
            except PETSc.Error:
                raise OptionError(f"-ngf_{o.name}: expected a {o.kind.__name__} "
                                  f"(got {opts.getString('ngf_' + o.name)!r})") from None
        if o.choices and value not in o.choices:
            raise OptionError(f"-ngf_{o.name}: {value!r} is not one of {', '.join(o.choices)}")
        if o.scene_key is not None and opts.hasName("ngf_" + o.name):
            from .scene import SCHEMA          # the scene key's own rule (e.g. > 0)
            check = SCHEMA["solver"][o.scene_key][2]
            problem = check(value) if check is not None else None
            if problem:
                raise OptionError(f"-ngf_{o.name}: {problem}")
        if o.bounds is not None and value is not None:
            low, high = o.bounds
            if (low is not None and value < low) or (high is not None and value > high):
                raise OptionError(f"-ngf_{o.name}: {value!r} is outside "
                                  f"[{'-inf' if low is None else f'{low:g}'}, "
                                  f"{'inf' if high is None else f'{high:g}'}]")
        values[o.name] = o.kind(value) if value is not None else None
    # a pseudo-time rule given on the command line is measured as given (user options win)
    if not opts.hasName("ngf_deep_tail_rule") and any(
            opts.hasName("ngf_" + name) for name in DEEP_TAIL_OPTIONS):
        values["deep_tail_rule"] = False
    return SolverConfig(**values)


def _shown(o: Option) -> str:
    if o.shown_default is not None:
        return o.shown_default
    d = _default(o)
    if o.choices:
        return "|".join(o.choices) + f" (default {d})"
    return {True: "1", False: "0"}.get(d, f"{d:g}" if isinstance(d, float) else str(d))


def help_text() -> str:
    """The ``-help`` lines of ngfpetsc's options, with the defaults the code uses."""
    from .presets import PRESETS
    lines = ["ngfpetsc options (scene keys solver.* give the same; the command line wins):"]
    for o in OPTIONS:
        key = f"-ngf_{o.name} <{_shown(o)}>"
        scene = f" (scene: solver.{o.scene_key})" if o.scene_key else ""
        lines.append(f"  {key:44s} {o.help}{scene}")
    lines += ["  presets (solver.preset): " + ", ".join(PRESETS),
              "  PETSc options of the nested solves: prefix coarse_ (grid levels before the "
              "scene's), continuation_, warm_; an unprefixed option applies to every solve"]
    return "\n".join(lines)


def mark_used() -> None:
    """Query every ``-ngf_*`` option once, so that ``-options_left`` never reports one of ours
    as unused merely because this run took a path that does not read it."""
    from petsc4py import PETSc
    opts = PETSc.Options()
    for o in OPTIONS:
        opts.hasName("ngf_" + o.name)


assert [f.name for f in fields(SolverConfig)] == [o.name for o in OPTIONS]
