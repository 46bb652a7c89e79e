"""What a calibration writes: ``fit.json`` (parameters, standard errors, correlations, misfit,
TAO's outcome, the history) and ``fit.png`` (the data against the fitted and the starting
model). Rank 0, atomically; the directory holds this fit's outputs only
(``output.clear_other_kind``)."""
from __future__ import annotations

from pathlib import Path

from .fit import FitResult
from .output import clear_other_kind, savefig, write_summary


SYMBOL = {"effects.mu_w": r"$\mu_w$", "material.A": r"$A$", "material.mu_s": r"$\mu_s$",
          "material.mu_2": r"$\mu_2$", "material.I_0": r"$I_0$", "material.phi": r"$\phi$"}
"""How the figure names a parameter."""


def fit_dict(res: FitResult) -> dict:
    from . import provenance
    from .scene import to_toml
    s = res.setup
    params = {}
    for k, key in enumerate(s.keys):
        params[key] = {"value": float(res.p[k]),
                       "stderr": None if res.stderr is None else float(res.stderr[k]),
                       "start": float(s.start[k]),
                       "bounds": [float(s.lower[k]), float(s.upper[k])]}
    data = []
    for k, o in enumerate(s.data.observations):
        row = {"kind": o.kind, "theta_deg": o.theta_deg, "value": o.value,
               "sigma_of_residual": o.sigma, "source": o.source}
        if o.position is not None:
            row["z" if o.kind == "v_wall" else "x"] = o.position
        if res.pred is not None:
            row["model"] = float(res.pred[k])
        if res.start_pred is not None:
            row["model_at_start"] = float(res.start_pred[k])
        data.append(row)
    history = [{k: v for k, v in e.items() if k != "pred"} for e in res.evaluations]
    return {
        "converged": res.converged,
        "failure": res.failure,
        "parameters": params,
        "correlation": None if res.correlation is None else res.correlation.tolist(),
        "misfit": res.misfit,
        "residual_variance": res.residual_variance,
        "n_data": len(s.data.observations),
        "weights": s.weights,
        "forward_solves": res.forward_solves,
        "tao": {"type": res.tao_type, "reason": res.reason, "iterations": res.iterations},
        "wall_time_s": round(res.wall_time_s, 3),
        "history": res.history,
        "evaluations": history,
        "failed_points": res.failed_points,
        "data": data,
        "scene_toml": to_toml(s.scene.data),
        "code": provenance.code(),
        "misfit_definition": "1/2 sum r_i^2; Q*: r = sqrt(w) (model - data) / sigma (sigma = "
                             "data without a sigma column); profiles: r = sqrt(w) (ln model - "
                             "ln data) / (sigma / data), 1 without sigma",
    }


def write_fit(res: FitResult, out_dir: Path, plot: bool = True) -> dict:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    clear_other_kind(out_dir, fit=True)
    d = fit_dict(res)
    write_summary(out_dir / "fit.json", d)
    if plot and res.pred is not None:
        fit_figure(res, out_dir / "fit.png")
    return d


def fit_figure(res: FitResult, path: Path):
    """One panel per data kind: measured points, the fitted model (lines through its values
    at the data's positions), the starting model dashed."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .plotting import STYLE, panel_letter
    s = res.setup
    obs = s.data.observations
    kinds = s.data.kinds()
    with plt.rc_context(STYLE):
        fig, axes = plt.subplots(1, len(kinds), figsize=(3.6 * len(kinds), 3.2), squeeze=False)
        for n, (ax, kind) in enumerate(zip(axes[0], kinds)):
            idx = [k for k, o in enumerate(obs) if o.kind == kind]
            if kind == "Q_star":
                order = sorted(idx, key=lambda k: obs[k].theta_deg)
                th = [obs[k].theta_deg for k in order]
                ax.plot(th, [obs[k].value for k in order], "o", mfc="none", color="k",
                        label="data")
                ax.plot(th, res.pred[order], "-", color="C0", label="fitted")
                if res.start_pred is not None:
                    ax.plot(th, res.start_pred[order], "--", color="C0", alpha=0.6,
                            label="start")
                ax.set_xlabel(r"$\theta$ (deg)")
                ax.set_ylabel(r"$Q^*$")
                ax.set_yscale("log")
            else:
                for c, theta in enumerate(sorted({obs[k].theta_deg for k in idx})):
                    sel = sorted((k for k in idx if obs[k].theta_deg == theta),
                                 key=lambda k: obs[k].position)
                    pos = [obs[k].position for k in sel]
                    col = f"C{c}"
                    ax.plot(pos, [obs[k].value for k in sel], "o", mfc="none", color=col,
                            label=rf"data, ${theta:g}^\circ$")
                    ax.plot(pos, res.pred[sel], "-", color=col)
                    if res.start_pred is not None:
                        ax.plot(pos, res.start_pred[sel], "--", color=col, alpha=0.6)
                ax.set_yscale("log")
                ax.set_xlabel(r"$z/d$" if kind == "v_wall" else r"$x/d$")
                ax.set_ylabel(r"$v_{\rm wall}/\sqrt{Gd}$" if kind == "v_wall"
                              else r"$v_{\rm surf}/\sqrt{Gd}$")
                ax.plot([], [], "-", color="0.3", label="fitted")
                ax.plot([], [], "--", color="0.3", label="start")
            ax.legend(fontsize=8, frameon=False)
            if len(kinds) > 1:
                panel_letter(ax, "abc"[n])
        title = ", ".join(f"{SYMBOL.get(k, k)} = {v:.4g}"
                          + (f" $\\pm$ {e:.2g}" if e is not None else "")
                          for k, v, e in zip(s.keys, res.p, res.stderr if res.stderr is not None
                                             else [None] * len(s.keys)))
        fig.suptitle(title, fontsize=9)
        fig.tight_layout()
        savefig(fig, path)
        plt.close(fig)
