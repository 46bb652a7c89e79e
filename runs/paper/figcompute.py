"""The solves behind the figures: ``compute_fig2``, ``compute_fig3`` and ``compute_fig45`` (one
per figure group, in ``COMPUTE``) run the scenes, the flow-rate-controlled runs and the theta
sweeps, and return what the cache keeps of them (grids, v as float32, profiles, scalars, wall
stick/slip): everything the records and the plots need. Nothing here reads a cache or draws.
``comm``: the communicator of every solve (default PETSc's world; ``figures.py`` under
``mpiexec`` gives each rank its groups on its own)."""
from __future__ import annotations

import time

import numpy as np

from figcommon import FIG2_ANGLES, FIG3_TARGETS, LAMBDA_WINDOWS, LOCAL_CELLS, ROOT
from figrecords import wall_record
from ngfpetsc.parallel import blocks
from ngfpetsc.quantities import decay_length, floor_margin_depth


def solve_scene(scene, X0=None, comm=None):
    """(solution, collected outputs); RuntimeError naming the scene if it did not converge."""
    from ngfpetsc.studies import solve_and_collect
    r = solve_and_collect(scene, X0=X0, comm=comm)
    return r.solution, r.data


def run_entry(sol, d: dict, kind: str) -> dict:
    """What the cache keeps of one solve: grid, v (float32), profiles, scalars, walls."""
    delta = sol.problem.wall_slip_delta if sol.problem is not None else 0.0
    return {"kind": kind, "spacing": [sol.grid.dx, sol.grid.dz], "W": sol.grid.W, "H": sol.grid.H,
            "x": np.asarray(d["x"], float), "z": np.asarray(d["z"], float),
            "v": np.asarray(d["v"], np.float32),
            "profiles": {k: np.asarray(v, float) for k, v in d["profiles"].items()},
            "scalars": dict(d["scalars"]), "walls": d["walls"], "wall_slip_delta": float(delta)}


def fig2_case(base, kind: str, sets: dict, label: str, angle: str, sp: float, comm=None):
    """One fig2 solve; the local rheology falls back to twice the spacing. (label, entry) or
    None if nothing converged."""
    t0 = time.perf_counter()
    try:
        sol, d = solve_scene(base.replace(**sets) if sets else base, comm=comm)
    except RuntimeError as exc:             # plot what converged, say what did not
        if kind != "local":
            print(f"  fig2 theta = {angle}: {label}: not converged ({exc}); left out", flush=True)
            return None
        print(f"  fig2 theta = {angle}: {label}: not converged ({exc}); trying {2 * sp:g} d",
              flush=True)
        label += f", {2 * sp:g} d"
        try:
            sol, d = solve_scene(base.replace(**dict(sets, **{"geometry.spacing": 2 * sp})),
                                 comm=comm)
        except RuntimeError as exc2:
            print(f"  fig2 theta = {angle}: {label}: not converged ({exc2}); left out", flush=True)
            return None
    entry = run_entry(sol, d, kind)
    entry["scalars"]["wall_time_s"] = round(time.perf_counter() - t0, 2)
    entry["scalars"]["newton_total"] = int(sol.snes_its_total)
    if kind == "steady":        # the stick/slip depth's bar: the grids 2h and 4h solved again
        from ngfpetsc.error_estimate import for_solution
        entry["error_estimate"] = for_solution(sol)
    print(f"  fig2 theta = {angle}: {label}: Q* = {entry['scalars']['Q_star']:.5g} "
          f"({time.perf_counter() - t0:.1f} s)", flush=True)
    return label, entry


def coarser_local_runs(base, sets: dict, sp: float, angle: str, comm=None) -> list[dict]:
    """The local law on the grids 2 sp and 4 sp (profiles and scalars only), for the
    grid-corrected curve of fig2 (``figrecords.grid_corrected_local``); stops at the first
    that does not converge."""
    out = []
    for k in (2, 4):
        try:
            sol, d = solve_scene(base.replace(**dict(sets, **{"geometry.spacing": k * sp})),
                                 comm=comm)
        except RuntimeError as exc:
            print(f"  fig2 theta = {angle}: local rheology, {k * sp:g} d: not converged "
                  f"({exc}); no grid correction from it", flush=True)
            break
        entry = run_entry(sol, d, "local")
        out.append({key: entry[key] for key in ("spacing", "profiles", "scalars")})
    return out


def compute_fig2(quick: bool, comm=None, targets=FIG2_ANGLES) -> dict:
    """The fig2 runs (steady, dynamic, local) at the angles ``targets`` (default both); the
    local law also on the two coarser grids of its grid correction."""
    from ngfpetsc.scene import load_scene
    sp = 0.25 if quick else 0.125
    angles = {}
    for angle in targets:
        base = load_scene(ROOT / "runs" / "paper" / f"fig2_theta{angle}.toml",
                          [f"geometry.spacing={sp}"])
        local = {"effects.rheology": "local", "material.A": None}
        runs = {}
        for kind, label, sets in (
                ("steady", "steady NGF", {}),
                ("dynamic", "dynamic NGF (1000 t_0)", {"effects.form": "dynamic"}),
                ("local", f"local rheology (eps = {base.effects.local_eps:g})", local)):
            got = fig2_case(base, kind, sets, label, angle, sp, comm=comm)
            if got:
                runs[got[0]] = got[1]
                if kind == "local" and got[1]["spacing"][0] == sp:
                    got[1]["coarser"] = coarser_local_runs(base, sets, sp, angle, comm=comm)
        angles[angle] = {"runs": runs, "local_eps": base.effects.local_eps}
    return {"spacing": sp, "angles": angles}


def compute_fig3(quick: bool, comm=None, targets=FIG3_TARGETS) -> dict:
    """The fig3 flow-rate controls (``targets``: their Q*, by default all four)."""
    from ngfpetsc.error_estimate import for_solution
    from ngfpetsc.flow_control import solve_flow_rate
    from ngfpetsc.output import collect
    from ngfpetsc.scene import load_scene
    sp = 1.0 if quick else 0.5
    runs = {}
    for q in targets:
        sc = load_scene(ROOT / "runs" / "paper" / f"fig3_w142_Q{q}.toml",
                        [f"geometry.spacing={sp}"])
        t0 = time.perf_counter()
        try:
            sol = solve_flow_rate(sc, verbose=comm is None, comm=comm)
            if not sol.converged:
                raise RuntimeError(sol.reason)
        except Exception as exc:       # NoFlowError or a failed solve: plot the others
            print(f"  fig3 Q* = {q}: not reached ({exc}); left out", flush=True)
            continue
        entry = run_entry(sol, collect(sol), "steady")
        entry["scalars"]["control"] = {k: sol.control[k] for k in
                                       ("theta_deg", "iterations", "solves_on_scene_grid")}
        entry["scalars"]["wall_time_s"] = time.perf_counter() - t0
        # the bars: the found angle solved again on 2h (1 d), ngfpetsc.error_estimate
        entry["error_estimate"] = for_solution(sol)
        runs[q] = entry
        print(f"  fig3 Q* = {q}: theta = {sol.control['theta_deg']:.4f} deg, "
              f"Q* = {entry['scalars']['Q_star']:.6g}, {sol.control['iterations']} solves "
              f"({sol.control['solves_on_scene_grid']} on {sp:g} d), "
              f"{time.perf_counter() - t0:.0f} s", flush=True)
    return {"spacing": sp, "runs": runs}


def lambda_by_window(d: dict, H: float) -> dict:
    """lambda fitted over [z_top, z_top + L] (L of LAMBDA_WINDOWS, floor margin kept), with
    z_top the top of the creeping zone (the start of the default window): how much the decay
    length depends on the window, i.e. how far the tail is from exponential."""
    lo = (d["scalars"].get("lambda_window") or [None])[0]
    if lo is None:
        return {}
    z, vc = d["profiles"]["z"], d["profiles"]["v_center"]
    floor = floor_margin_depth(H)
    out = {}
    for L in LAMBDA_WINDOWS:
        lam = decay_length(z, vc, (lo, lo + L))["lambda"] if lo + L <= floor else None
        if lam is not None:
            out[f"{L:g}"] = lam
    return out


def sweep_scene(W: float, H: float, spacing, theta: float, local: bool):
    from ngfpetsc.scene import scene_from_dict
    raw = {"geometry": {"W": W, "H": H, "spacing": spacing}, "control": {"theta_deg": theta}}
    if local:
        raw["effects"] = {"rheology": "local"}      # A unset: the local law's A = 0
    return scene_from_dict(raw)


SWEEP_KEYS = ("Q_star", "Q_prime", "v_max", "v_max_prime", "h_flow", "lambda")


def theta_sweep(W: float, spacing, thetas, H: float = 20.0, local: bool = False,
                profiles: bool = False, estimate: bool = False, comm=None):
    """One row per angle (scalars, lambda by window, wall stick/slip; with ``profiles`` also
    z, v_center and the lambda window; with ``estimate`` the grid-error estimate of
    ``ngfpetsc.error_estimate``, the grids 2h and 4h solved again at that angle). NGF sweeps
    are warm-started from the previous angle and must converge; the local rheology starts cold
    (warm starts failed there) and an angle that does not converge is left out."""
    from ngfpetsc.error_estimate import for_solution
    rows, X = [], None
    what = f"sweep W = {W:g}" + (" (local)" if local else "")
    for th in thetas:
        t0 = time.perf_counter()
        try:
            sol, d = solve_scene(sweep_scene(W, H, spacing, th, local), X0=X, comm=comm)
        except RuntimeError as exc:
            if not local:
                raise
            print(f"  {what}: theta = {th}: not converged ({exc}); left out", flush=True)
            continue
        X = None if local else sol.start_state
        s = d["scalars"]
        row = {"theta_deg": th, **{k: s[k] for k in SWEEP_KEYS},
               "lambda_by_window": lambda_by_window(d, H), "wall": wall_record(d["walls"])}
        if estimate:
            row["error_estimate"] = for_solution(sol)
        if profiles:
            row.update(lambda_window=s["lambda_window"], H=H,
                       z=np.asarray(d["profiles"]["z"], float),
                       v_center=np.asarray(d["profiles"]["v_center"], float))
        rows.append(row)
        print(f"  {what}: theta = {th} -> Q* = {s['Q_star']:.4g}, lambda = {s['lambda']} "
              f"({time.perf_counter() - t0:.1f} s)", flush=True)
    return rows


W19_THETAS = [30.0, 29.0, 28.0, 27.0, 26.0, 25.0, 24.0, 23.0, 22.5, 22.0]
W142_THETAS = [30.0, 29.5, 29.0, 28.5, 28.0, 27.5, 27.0, 26.5, 26.0, 25.0, 24.0, 23.5, 23.0,
               22.5, 22.0, 21.75]
"""W = 142 at 1 d, steep first (each angle warm-started from the one before): to 30 deg, so that
the widths overlap over Q' = 5e-5 to 1e-2 in Fig. 4; half-degree steps above 26 deg, where from
1 deg away the warm start failed at 29 and 27 deg and the cold fallback took 30 s each (2.5 to
3 s per angle with half-degree steps; one-off)."""
LOCAL_THETAS = [30.0, 28.0, 26.0, 24.0, 23.0, 22.0]
LAMBDA_WIDTHS = [12.0, 19.0, 38.0, 71.0, 142.0]


def local_spacing(W: float, H: float, cells: int = LOCAL_CELLS) -> list[float]:
    """[dx, dz] with ``cells`` cells across W and square-ish cells that divide H."""
    dx = W / cells
    return [dx, H / round(H / dx)]


def compute_fig45(quick: bool, comm=None, targets=(0, 1)) -> dict:
    """The fig4 and fig5 sweeps. ``targets = (b, n)``: block b of n of every sweep's angles
    (``ngfpetsc.parallel.blocks``, the rule of ``sweep.ranks_per_point``: contiguous, in order,
    each block a chain of warm starts whose first angle starts cold); (0, 1) is all of them.
    The blocks' caches concatenate to the whole (``figures.merge_parts``)."""
    block, count = targets

    def mine(thetas):
        return [thetas[k] for k in blocks(len(thetas), count)[block]]

    rows = theta_sweep(19.0, 0.25, mine(W19_THETAS), estimate=True, comm=comm)
    deep = theta_sweep(19.0, 0.5, mine(W19_THETAS), H=60.0, comm=comm)  # lambda off the floor
    wide = theta_sweep(142.0, 1.0, mine(W142_THETAS[::3] if quick else W142_THETAS), H=140.0,
                       comm=comm)
    thetas = mine(LOCAL_THETAS[::2] if quick else LOCAL_THETAS)
    local = {f"{W:g}": {"spacing": local_spacing(W, H),
                        "rows": theta_sweep(W, local_spacing(W, H), thetas, H=H, local=True,
                                            comm=comm),
                        # the grid with half the cells: the curves' grid correction
                        "coarse": {"spacing": local_spacing(W, H, LOCAL_CELLS // 2),
                                   "rows": theta_sweep(W, local_spacing(W, H, LOCAL_CELLS // 2),
                                                       thetas, H=H, local=True, comm=comm)}}
             for W, H in ((19.0, 20.0), (142.0, 140.0))}
    widths = [theta_sweep(W, 1.0, [24.0], H=max(60.0, W), profiles=True, comm=comm)[0]
              for W in mine(LAMBDA_WIDTHS)]   # H = max(60, W): every fit window far above the floor
    return {"sweep_w19": rows, "sweep_w19_H60": deep, "sweep_w142": wide, "local": local,
            "lambda_vs_W": {"W": LAMBDA_WIDTHS, "rows": widths, "theta_deg": 24.0,
                            "spacing": 1.0}}


COMPUTE = {"fig2": compute_fig2, "fig3": compute_fig3, "fig45": compute_fig45}
