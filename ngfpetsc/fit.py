"""Calibration: fit scene parameters to measurements (``ngfpetsc fit SCENE.toml``).

The scene's ``[fit]`` table names the parameters p (numeric [material] / [effects] keys) and
the data (``ngfpetsc.fit_data``: flow curves Q*(theta), wall and surface velocity profiles).
Each distinct angle of the data is one forward solve of the scene's steady equations,
warm-started from the same angle's solution of the previous evaluation (else from the
previous angle's). The misfit is the weighted least squares

    m(p) = 1/2 sum_i r_i(p)^2,    r_i = sqrt(w_kind) (pred_i - data_i) / sigma_i   (Q*)
                                  r_i = sqrt(w_kind) (ln pred_i - ln data_i) / sigma_i (profiles)

(``fit_data`` says why relative for Q* and in ln v for profiles). PETSc's TAO minimises it
within bounds; every TAO option is reachable (``-tao_type``, ``-tao_monitor``, ``-tao_gatol``,
``-tao_max_it``). The default is Gauss-Newton, TAO's ``brgn`` (bounded, regularised), fed
with the residuals and their Jacobian d r / d p from the tangent sensitivities
(``ngfpetsc.sensitivity``: one linear solve per parameter and angle with the converged
Jacobian, no new nonlinear solve). Gradient-based types (``-tao_type blmvm``, ``bqnls``) get
dm/dp from the adjoint (one transposed solve per angle).

TAO runs on each rank on the same (replicated) parameter vector, the forward solves on all
ranks. Parameters are scaled by their starting values inside TAO (x = p / |p_0|), so that
mu_w ~ 0.3 and A ~ 0.5 weigh alike.

Uncertainty: the Gauss-Newton covariance ``C = s^2 (J^T J)^-1`` at the fitted point, J = d r /
d p, scaled by the residual variance s^2 = sum r_i^2 / (n - n_p) (with sigma columns that
match the data's scatter, s^2 is about 1); standard errors sqrt(C_kk) and correlations.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import parallel
from .fit_data import FitData, read as read_data
from .scene import Scene, SceneError, scene_from_dict, value_range


class FitError(RuntimeError):
    """A forward solve failed during the fit (no steady flow at a data angle for some
    parameter values, or a solve that did not converge); the message says where."""


class FitInterrupted(RuntimeError):
    """Ctrl-C during the fit."""


FAILED_MISFIT_FACTOR = 1e6
"""A point whose forward solve fails is given this many times the largest misfit seen."""


@dataclass
class FitSetup:
    """What a [fit] table asks: the scene to solve (without [fit] and [control]), the
    parameter keys with start, bounds and scale, the data and the weights per kind."""
    scene: Scene
    keys: list[str]
    start: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    data: FitData
    weights: dict
    ranks_per_angle: int | None = None
    """MPI ranks per forward solve: N ranks solve N / k angles at a time (default all)."""
    misfit_rtol: float = 1e-6
    """The fit stops when an iteration lowers the misfit by less than this fraction of it
    (``fit.misfit_rtol``): at the optimum of a fit to noisy data the gradient does not vanish,
    because the forward map has a kink wherever a wall node switches between stick and slip.
    On W = 19 with flow curve, wall and surface profiles the misfit then fell by 1.1e-6, 4e-7,
    ... 1.3e-9 of itself per iteration, the parameters moving by a millionth (a thousandth of
    their standard errors), until TAO's line search failed after 597 forward solves
    (runs/calibration/results/identifiability.md of commit 8159d81); the stop ends it after
    55 (the file now)."""

    @property
    def scale(self) -> np.ndarray:
        return np.where(self.start != 0, np.abs(self.start), 1.0)

    def scene_at(self, p: np.ndarray, theta_deg: float) -> Scene:
        d = {k: dict(v) for k, v in self.scene.data.items()}
        for key, value in zip(self.keys, p):
            section, name = key.split(".")
            d[section][name] = float(value)
        d["control"] = {"theta_deg": float(theta_deg)}
        return scene_from_dict(d, name=self.scene.name)


def setup_from_scene(scene: Scene, base: Path) -> FitSetup:
    """The :class:`FitSetup` of a scene with a [fit] table (data paths relative to ``base``,
    the scene file's directory). Raises SceneError naming the key or file at fault."""
    fit = scene.data["fit"]
    keys = list(fit["parameters"])
    start, lower, upper = [], [], []
    for key in keys:
        section, name = key.split(".")
        value = fit["start"].get(key, scene.data[section].get(name))
        if value is None:
            raise SceneError(f"fit.start.{key}: no starting value (the scene has none)")
        lo, hi = fit["bounds"].get(key, value_range(key))
        if not lo <= value <= hi:
            raise SceneError(f"fit.bounds.{key}: [{lo:g}, {hi:g}] excludes the start {value:g}")
        start.append(float(value))
        lower.append(float(lo))
        upper.append(float(hi))
    data = read_data(fit["data"], base)
    d = {k: dict(v) for k, v in scene.data.items() if k not in ("fit", "control")}
    solve_scene = scene_from_dict(dict(d, control={"theta_deg": data.angles[0]}),
                                  name=scene.name)
    setup = FitSetup(solve_scene, keys, np.array(start), np.array(lower), np.array(upper),
                     data, {k: float(fit["weights"].get(k, 1.0))
                            for k in ("Q_star", "v_wall", "v_surf")},
                     ranks_per_angle=fit.get("ranks_per_angle"),
                     misfit_rtol=float(fit.get("misfit_rtol", 1e-6)))
    for theta in data.angles:            # every angle must admit steady flow at the start
        sc = setup.scene_at(setup.start, theta)
        t, m = math.tan(sc.theta), sc.material
        if not m.mu_s < t < m.mu_2:
            raise SceneError(f"fit.data: theta_deg = {theta:g} has no steady flow at the start "
                             f"(tan(theta) = {t:.4f} is not between mu_s = {m.mu_s:g} and "
                             f"mu_2 = {m.mu_2:g})")
    return setup


@dataclass
class Evaluation:
    """The forward map at one parameter point: predictions, residuals, misfit."""
    p: np.ndarray
    pred: np.ndarray
    r: np.ndarray
    dr_dpred: np.ndarray
    solutions: dict = field(repr=False)      # theta -> Solution
    failed: str | None = None                # why a forward solve failed at p

    @property
    def misfit(self) -> float:
        return 0.5 * float(self.r @ self.r)


class ForwardMap:
    """Parameters -> forward solves at every data angle -> residuals, with derivatives.

    The last evaluation is kept, so the residual, Jacobian, objective and gradient callbacks
    of one TAO iterate share one set of solves; each angle's last converged solution starts
    the next solve at that angle."""

    def __init__(self, setup: FitSetup, comm=None, verbose: bool = True):
        from .config import read as read_config
        from .strategy import Strategy
        from petsc4py import PETSc
        self.setup, self.verbose = setup, verbose
        self.strategy = Strategy(read_config(setup.scene.solver))
        world = comm or PETSc.COMM_WORLD
        self.world = world.tompi4py()
        self.sub, color, groups = parallel.groups_of(
            self.world, setup.ranks_per_angle or self.world.Get_size())
        self.comm = PETSc.Comm(self.sub) if self.sub is not None else world
        angles = setup.data.angles
        self.mine = [angles[k] for k in parallel.blocks(len(angles), groups)[color]]
        """This group's angles: a contiguous block (a warm chain), ascending."""
        self.lead = self.comm.getRank() == 0    # speaks for its group in the world's sums
        self.warm: dict = {}
        self.last: Evaluation | None = None
        self.solves = 0
        self.evaluations: list[dict] = []     # every point evaluated: p and misfit
        self.sens: dict = {}                   # theta -> Sensitivity at self.last
        self.obs: dict = {}                    # (theta, grid id) -> Observables
        self.failures: list[dict] = []         # points whose forward solve failed

    def evaluate(self, p: np.ndarray) -> Evaluation:
        """The forward map at p. A point whose forward solve fails gets a misfit
        ``FAILED_MISFIT_FACTOR`` times the largest seen (residuals scaled up, no derivatives),
        so that TAO's line search backs off from it; :meth:`failed_at` tells the driver."""
        p = np.asarray(p, dtype=float)
        if self.last is not None and np.array_equal(self.last.p, p):
            return self.last
        self._drop_sensitivities()
        try:
            return self._evaluate(p)
        except FitError as exc:
            self.failures.append({"parameters": p.tolist(), "reason": str(exc)})
            worst = max([e["misfit"] for e in self.evaluations] + [1.0])
            n = len(self.setup.data.observations)
            r = np.full(n, math.sqrt(2.0 * FAILED_MISFIT_FACTOR * worst / n))
            self.last = Evaluation(p.copy(), np.full(n, math.nan), r, np.zeros(n), {},
                                   failed=str(exc))
            return self.last

    def failed_at(self, p) -> str | None:
        """The reason the forward solve failed at p (None if it did not, or was not run)."""
        return next((f["reason"] for f in reversed(self.failures)
                     if np.array_equal(f["parameters"], np.asarray(p, dtype=float))), None)

    def _evaluate(self, p: np.ndarray) -> Evaluation:
        pred = np.zeros(len(self.setup.data.observations))
        solutions, prev, solved, failure = {}, None, 0, None
        try:
            for theta in self.mine:
                solved += 1
                prev = self._solve_angle(p, theta, prev, pred, solutions)
        except FitError as exc:
            failure = str(exc)
        # every group's outcome to every rank (each group's first rank speaks for it)
        said = self.world.allgather((failure, solved, pred) if self.lead else None)
        said = [s for s in said if s is not None]
        self.solves += sum(s[1] for s in said)
        failure = next((s[0] for s in said if s[0]), None)
        if failure:
            raise FitError(failure)
        pred = np.sum([s[2] for s in said], axis=0)
        r, dr = self._residuals(pred)
        self.last = Evaluation(p.copy(), pred, r, dr, solutions)
        self.evaluations.append({"parameters": p.tolist(), "misfit": self.last.misfit,
                                 "forward_solves": self.solves, "pred": pred.tolist()})
        return self.last

    def _solve_angle(self, p, theta, prev, pred, solutions):
        """One forward solve on this group's ranks; fills its observations into ``pred``."""
        from .column import NoFlowError
        from .observables import Observables
        from .solver import failure_message, solve
        data = self.setup.data
        scene = self.setup.scene_at(p, theta)
        X0 = self.warm.get(theta, prev)
        try:
            # trial points outside the physical domain make NaNs the solver handles
            with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
                sol = solve(scene, X0=X0, verbose=False, comm=self.comm, starts_others=True)
        except NoFlowError as exc:
            raise FitError(f"no steady flow at theta_deg = {theta:g} for "
                           f"{self.describe(p)}: {exc}") from None
        if sol.static or not sol.converged:
            why = ("tan(theta) <= mu_s, nothing flows" if sol.static
                   else failure_message(sol))
            raise FitError(f"the forward solve at theta_deg = {theta:g} failed for "
                           f"{self.describe(p)}: {why}")
        idx = data.at(theta)
        obs = self.obs.get(theta)
        if obs is None or obs.grid is not sol.grid:
            obs = self.obs[theta] = Observables(sol.grid, [data.observations[k] for k in idx])
        pred[idx] = obs.predict(sol.X)
        solutions[theta] = sol
        self.warm[theta] = sol.start_state
        return sol.start_state

    def _residuals(self, pred: np.ndarray):
        obs = self.setup.data.observations
        r, dr = np.zeros(len(obs)), np.zeros(len(obs))
        for k, o in enumerate(obs):
            w = math.sqrt(self.setup.weights[o.kind])
            if o.kind == "Q_star":
                r[k] = w * (pred[k] - o.value) / o.sigma
                dr[k] = w / o.sigma
            else:
                if not pred[k] > 0:
                    where = "z" if o.kind == "v_wall" else "x"
                    raise FitError(f"the model's {o.kind} at theta_deg = {o.theta_deg:g}, "
                                   f"{where} = {o.position:g} is {pred[k]:.3g}, not > 0: no "
                                   "log-misfit there (leave that point out)")
                r[k] = w * (math.log(pred[k]) - math.log(o.value)) / o.sigma
                dr[k] = w / (o.sigma * pred[k])
        return r, dr

    def _sensitivity(self, theta):
        from .sensitivity import Sensitivity
        s = self.sens.get(theta)
        if s is None:
            sol = self.last.solutions[theta]
            s = self.sens[theta] = Sensitivity(
                sol, lambda sc, g=sol.grid: self.strategy.problem(sc, g))
        return s

    def _drop_sensitivities(self):
        for s in self.sens.values():
            s.destroy()
        self.sens = {}

    def gradient(self, p: np.ndarray) -> np.ndarray:
        """dm/dp by the adjoint: one transposed solve per angle."""
        ev = self.evaluate(p)
        grad = np.zeros(len(self.setup.keys))
        if ev.failed:
            return grad
        for theta in self.mine:
            idx = self.setup.data.at(theta)
            weights = ev.r[idx] * ev.dr_dpred[idx]
            grad += self._sensitivity(theta).adjoint_gradient(
                self.obs[theta], weights, self.setup.keys)
        return self._world_sum(grad)

    def _world_sum(self, local: np.ndarray) -> np.ndarray:
        """The sum over groups of each group's (replicated) contribution, on every rank."""
        from . import parallel
        return parallel.total(self.world, local if self.lead else np.zeros_like(local))

    def jacobian(self, p: np.ndarray) -> np.ndarray:
        """d r_i / d p_k (observations x parameters) by the tangent: one solve per parameter
        and angle."""
        ev = self.evaluate(p)
        out = np.zeros((len(ev.r), len(self.setup.keys)))
        if ev.failed:
            return out
        for theta in self.mine:
            idx = self.setup.data.at(theta)
            dpred = self._sensitivity(theta).tangent(self.obs[theta], self.setup.keys)
            out[idx] = ev.dr_dpred[idx, None] * dpred
        return self._world_sum(out)

    def check_derivatives(self, p: np.ndarray, rel_step: float = 1e-6) -> list[dict]:
        """The adjoint gradient and the tangent Jacobian at p against central differences of
        the whole forward map (new nonlinear solves at p_k +- rel_step p_k, to the scene's
        tolerance: give it a tight ``solver.pointwise_rtol``). The map is piecewise smooth
        (a kink wherever a wall node switches between stick and slip, as close as 1e-4
        relative in a parameter), so the step is small. One row per parameter: both
        values and the relative errors (the tangent's as the largest over residuals)."""
        p = np.asarray(p, dtype=float)
        self.evaluate(p)
        grad, J = self.gradient(p), self.jacobian(p)
        rows = []
        for k, key in enumerate(self.setup.keys):
            h = rel_step * p[k]
            e = np.zeros_like(p)
            e[k] = h
            rp = self.evaluate(p + e).r.copy()
            rm = self.evaluate(p - e).r.copy()
            fd = (0.5 * rp @ rp - 0.5 * rm @ rm) / (2 * h)
            col = (rp - rm) / (2 * h)
            rows.append({"parameter": key, "value": float(p[k]), "fd_gradient": float(fd),
                         "adjoint_gradient": float(grad[k]),
                         "adjoint_relative_error": abs(fd - grad[k]) / abs(fd),
                         "tangent_relative_error": float(np.max(np.abs(col - J[:, k]))
                                                         / np.max(np.abs(col))),
                         "tangent_gradient": float(J[:, k] @ self.evaluate(p).r)})
        return rows

    def describe(self, p) -> str:
        return ", ".join(f"{k} = {v:.6g}" for k, v in zip(self.setup.keys, p))

    def destroy(self):
        self._drop_sensitivities()
        if self.sub is not None:
            self.sub.Free()
            self.sub = None


def covariance(J: np.ndarray, r: np.ndarray) -> tuple[np.ndarray | None, float | None]:
    """Gauss-Newton covariance s^2 (J^T J)^-1 with s^2 = |r|^2 / (n - n_p); (None, None) when
    there are no more data than parameters or J^T J is singular."""
    n, k = J.shape
    if n <= k:
        return None, None
    s2 = float(r @ r) / (n - k)
    try:
        return s2 * np.linalg.inv(J.T @ J), s2
    except np.linalg.LinAlgError:
        return None, s2


@dataclass
class FitResult:
    setup: FitSetup
    p: np.ndarray
    misfit: float
    reason: str
    iterations: int
    tao_type: str
    history: list
    forward_solves: int
    evaluations: list
    start_pred: np.ndarray | None
    pred: np.ndarray | None
    stderr: np.ndarray | None = None
    correlation: np.ndarray | None = None
    residual_variance: float | None = None
    failure: str | None = None
    wall_time_s: float = 0.0
    failed_points: list = field(default_factory=list)
    """Trial points whose forward solve failed (TAO's line search backed off from them)."""

    @property
    def converged(self) -> bool:
        return self.failure is None and self.reason.startswith("CONVERGED")


class _TaoProblem:
    """The TAO callbacks of a fit (residual, its Jacobian, objective and gradient, monitor)
    on the scaled parameters x = p / scale, and what the monitor records: the iteration
    history and why the fit was stopped from outside TAO (``stop``)."""

    def __init__(self, setup: FitSetup, fwd: ForwardMap, comm, verbose: bool):
        self.setup, self.fwd, self.comm, self.verbose = setup, fwd, comm, verbose
        self.history: list = []
        self.stop: dict = {}

    def params(self, vec) -> np.ndarray:
        return vec.getArray(readonly=True) * self.setup.scale

    def guarded(self, fn):
        """``fn`` with Ctrl-C recorded as the stop reason (a failed forward solve is an
        evaluation, not an exception)."""
        def call(*args):
            try:
                return fn(*args)
            except KeyboardInterrupt:
                self.stop["why"] = "interrupted"
                raise
        return call

    def residual(self, tao, X, R):
        R.setArray(self.fwd.evaluate(self.params(X)).r)

    def jacobian(self, tao, X, J, P):
        Jm = self.fwd.jacobian(self.params(X)) * self.setup.scale[None, :]
        n_obs, n_p = Jm.shape
        J.setValues(range(n_obs), range(n_p), Jm.ravel())
        J.assemble()

    def objective_gradient(self, tao, X, G):
        ev = self.fwd.evaluate(self.params(X))
        G.setArray(self.fwd.gradient(self.params(X)) * self.setup.scale)
        return ev.misfit

    def monitor(self, tao):
        from petsc4py import PETSc

        from . import interrupt
        its, f, gnorm, _, _, _ = tao.getSolutionStatus()
        p = self.params(tao.getSolution())
        fwd = self.fwd
        m = next((e["misfit"] for e in reversed(fwd.evaluations)
                  if np.array_equal(e["parameters"], p)), None)
        self.history.append({"it": its, "parameters": p.tolist(), "misfit": m,
                             "gradient_norm": gnorm, "forward_solves": fwd.solves})
        if self.verbose:
            PETSc.Sys.Print(f"  fit {its:3d}  {fwd.describe(p)}  misfit "
                            + (f"{m:.4e}" if m is not None else "?")
                            + f"  |grad| {gnorm:.2e}  forward solves {fwd.solves}")
        if interrupt.requested(self.comm):
            self.stop["why"] = "interrupted"
            tao.setConvergedReason(PETSc.TAO.Reason.DIVERGED_USER)
        elif self.stalled():
            self.stop["converged"] = f"misfit decrease below {self.setup.misfit_rtol:g} of it"
            tao.setConvergedReason(PETSc.TAO.Reason.CONVERGED_USER)

    def stalled(self) -> bool:
        """The last iteration lowered the misfit by less than ``misfit_rtol`` of it, with the
        gradient already a thousandth of its start (not a stall far from the optimum)."""
        h = self.history
        if len(h) < 2 or h[-1]["misfit"] is None or h[-2]["misfit"] is None:
            return False
        near = h[-1]["gradient_norm"] <= 1e-3 * h[0]["gradient_norm"]
        drop = h[-2]["misfit"] - h[-1]["misfit"]
        return near and drop <= self.setup.misfit_rtol * h[-1]["misfit"]


def _make_tao(cb: _TaoProblem, x):
    """TAO (brgn by default, ``-tao_*`` options apply) on ``cb``'s callbacks within the
    setup's bounds, started from ``x``; returns (tao, the TAO that iterates and decides:
    brgn's subsolver, the PETSc objects to destroy)."""
    from petsc4py import PETSc
    setup, self_comm = cb.setup, PETSc.COMM_SELF
    s, n_p, n_obs = setup.scale, len(setup.keys), len(setup.data.observations)
    tao = PETSc.TAO().create(comm=self_comm)
    tao.setType(PETSc.TAO.Type.BRGN)
    R = PETSc.Vec().createSeq(n_obs, comm=self_comm)
    Jm = PETSc.Mat().createDense((n_obs, n_p), comm=self_comm)
    Jm.setUp()
    tao.setResidual(cb.guarded(cb.residual), R)
    tao.setJacobianResidual(cb.guarded(cb.jacobian), Jm, Jm)
    tao.setObjectiveGradient(cb.guarded(cb.objective_gradient), None)
    lo = PETSc.Vec().createSeq(n_p, comm=self_comm)
    hi = PETSc.Vec().createSeq(n_p, comm=self_comm)
    lo.setArray(np.where(np.isfinite(setup.lower), setup.lower / s, PETSc.NINFINITY))
    hi.setArray(np.where(np.isfinite(setup.upper), setup.upper / s, PETSc.INFINITY))
    tao.setVariableBounds(lo, hi)
    tao.setSolution(x)
    tao.setFromOptions()
    tao.setUp()
    # brgn solves the Gauss-Newton problem with its subsolver, which iterates and decides
    inner = tao.getBRGNSubsolver() if tao.getType() == PETSc.TAO.Type.BRGN else tao
    inner.setMonitor(cb.monitor)
    return tao, inner, (R, Jm, lo, hi)


def run_fit(setup: FitSetup, comm=None, verbose: bool = True) -> FitResult:
    """Minimise the misfit with TAO from the setup's start; returns the result, with the
    best point evaluated so far when a forward solve fails or Ctrl-C stops it."""
    from petsc4py import PETSc
    fwd = ForwardMap(setup, comm, verbose)
    x = PETSc.Vec().createSeq(len(setup.keys), comm=PETSc.COMM_SELF)
    x.setArray(setup.start / setup.scale)
    t0 = time.perf_counter()
    cb = _TaoProblem(setup, fwd, comm, verbose)
    tao, inner, objects = _make_tao(cb, x)
    try:
        tao.solve(x)
    except (PETSc.Error, KeyboardInterrupt):
        if "why" not in cb.stop:
            raise
    failure = cb.stop.get("why") or None
    failure = failure or fwd.failed_at(cb.params(x))     # TAO stopped where no solve converged
    reason = _reason_name(inner.getConvergedReason())
    if reason == "CONVERGED_USER" and cb.stop.get("converged"):
        reason = f"CONVERGED_MISFIT_RTOL ({cb.stop['converged']})"
    result = _fit_result(setup, fwd, cb.history, reason, inner.getIterationNumber(),
                         tao.getType(), failure)
    result.wall_time_s = time.perf_counter() - t0
    for obj in (tao, x) + objects:
        obj.destroy()
    fwd.destroy()
    if failure == "interrupted":
        raise FitInterrupted(result)
    return result


def _fit_result(setup: FitSetup, fwd: ForwardMap, history: list, reason: str,
                iterations: int, tao_type: str, failure) -> FitResult:
    """The result at the best point evaluated, with its uncertainty unless interrupted."""
    best = min(fwd.evaluations, key=lambda e: e["misfit"]) if fwd.evaluations else None
    result = FitResult(setup=setup, p=np.array(best["parameters"]) if best else setup.start,
                       misfit=best["misfit"] if best else math.nan, reason=reason,
                       iterations=iterations, tao_type=tao_type, history=history,
                       forward_solves=fwd.solves, evaluations=fwd.evaluations,
                       start_pred=None, pred=None, failure=failure,
                       failed_points=fwd.failures)
    if fwd.evaluations and failure != "interrupted":
        _uncertainty(result, fwd)
    if fwd.evaluations:
        result.start_pred = np.array(fwd.evaluations[0]["pred"])     # (the first is the start)
        if result.pred is None:
            result.pred = np.array(best["pred"])
    return result


def _uncertainty(result: FitResult, fwd: ForwardMap):
    """Predictions, standard errors and correlations at the best point (its forward solves
    again if the last evaluation was elsewhere: warm, a few Newton steps)."""
    ev = fwd.evaluate(result.p)
    if ev.failed:        # the warm re-solve failed where the first one converged: no error bars
        return
    J = fwd.jacobian(result.p)
    result.pred = ev.pred
    C, s2 = covariance(J, ev.r)
    result.residual_variance = s2
    if C is not None:
        se = np.sqrt(np.maximum(np.diag(C), 0.0))
        result.stderr = se
        with np.errstate(invalid="ignore", divide="ignore"):
            result.correlation = C / np.outer(se, se)


def _reason_name(code: int) -> str:
    from petsc4py import PETSc
    names = {getattr(PETSc.TAO.Reason, n): n for n in dir(PETSc.TAO.Reason)
             if not n.startswith("_")}
    return names.get(code, str(code))
