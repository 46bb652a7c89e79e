"""Regenerate the paper's figures (Liu & Henann) into docs/figures/: solve, cache, plot.

    python runs/paper/figures.py [--only fig2,fig3,fig4,fig5] [--quick] [--replot]

Solving and plotting are separate. The compute part of each figure group (fig2; fig3; fig4 and
fig5, which share their sweeps) stores everything its plots need (fields as float32, profiles,
scalars, wall stick/slip) in ``runs/paper/results/figures_cache/<group>.npz`` (not committed);
``--replot`` redraws the figures and rewrites ``docs/figures/figures.json`` from those caches
without solving (the ``timing_s`` record of the last computing run is kept). ``--only`` picks
groups in either mode; ``--quick`` computes on coarser grids (below).

What each figure shows (depth z below the free surface points down in every field and
v_wall panel; the stick/slip boundary is where the grains stop slipping on the side wall,
``ngfpetsc.quantities.wall_state``):

* ``fig2.png``: W = 19, H = 20, 0.125 d (``--quick``: 0.25 d), theta = 26.1 and 28.0 deg
  (``runs/paper/fig2_theta*.toml``). (a), (b) linear contours of v of the steady NGF form, with
  dashed isolines v = 10^-k for the creeping bulk and the wall's sticking part as a thick bar;
  (c) v_wall(z) = v(x = 1 d, z) linear and (d) semi-log for the steady form (solid; its
  stick/slip boundary with its grid-convergence index from 0.25 and 0.5 d), the dynamic
  form (dotted; TS to 1000 t_0) and the local rheology (dashed; A = 0, ``local_eps`` = 1e-4, the
  grid twice as coarse if the paper grid fails, said in the label), each angle one colour; the
  local curve grid-corrected (Richardson from 0.125, 0.25 and 0.5 d, down to where the grids
  part, ``figrecords.grid_corrected_local``) over its 0.125 d curve drawn thin;
  model curves carry no markers (the paper's symbols are measurements); open diamonds mark the
  stick/slip boundary. The local curve stops before it falls
  below FLOOR_CUT = 5 times the creep floor of the regularised wall law (slip velocity
  100 eps^2 = 1e-6, the grey line), where it bends into that floor. ``fig2_theta26.1.png`` and
  ``fig2_theta28.0.png`` show one angle each (field, linear, semi-log).
* ``fig3.png``: W = 142, H = 140, 0.5 d (``--quick``: 1 d), Q* = 4.4, 15, 40 and 91 with theta
  found by flow-rate control (``runs/paper/fig3_w142_Q*.toml``): (a), (b) linear v for 4.4 and
  91 (dashed isolines and stick bars as in fig2); the paper's panel letters: (c) v_wall(z)
  linear over the flowing layer (down to the deepest stick/slip boundary), (d) v_surf(x), (e)
  v_wall semi-log down to 1e-8 of its largest value (``figplots.LOG_CLIP``); Q* defined in the
  caption; bars: the grid-convergence index of the stick/slip depth and (d) of v_max, from the
  found angle solved again on 1 d (``ngfpetsc.error_estimate``).
* ``fig4.png``: (a) tan(theta) and (b) v'_max against Q' for the NGF model, W = 19 (0.25 d, H = 20,
  22 to 30 deg) and W = 142 (1 d, H = 140, 21.75 to 26 deg; warm-started sweeps), the four 0.5 d
  flow-rate-controlled runs of fig3 as markers, each NGF curve with its grid-convergence index
  (W = 19 at every angle from 0.5 and 1 d; the fig3 runs from 1 d; the 1 d sweep's own at the
  fig3 angles, ``figrecords.coarse_point``) as bars and its largest value in the legend, and
  the local rheology for W = 19 (0.5 d) and
  W = 142 (the same 38 cells across the width, 3.7 d), whose collapse is exact up to the grid:
  thin on 38 cells, and grid-corrected from 38 and 19 cells with Q''s GCI as a bar where the
  two grids are within 10 % (``figrecords.corrected_local_sweep``).
  The largest differences between the curves of the two widths go to figures.json
  (``fig4_collapse``, ``fig4_collapse_local``).
* ``fig5.png``: (a) h/d and lambda/d against Q' for W = 19 (the fig4 sweep with its
  grid-convergence index as bars, and lambda again with H = 60, where the floor is far from the
  fit window); (b) lambda/d against W/d for W = 12, 19, 38,
  71, 142 at 1 d, 24 deg, H = max(60, W), with the least-squares power law and the W^(1/4) law
  with its least-squares prefactor, open markers for the 10 d and 20 d fit windows; (c) the
  centre-line tails ln v_center against z - z_top with the default 5 d fit window shaded and the
  fitted lines; (d) the local decay length -1 / (d ln v_center / dz) over the same depths, the
  fitted lambda as a black bar over the window.

``--quick`` uses the coarser grids above and fewer W = 142 and local-rheology angles. Progress and
the total time are printed; the numbers behind every figure go to ``docs/figures/figures.json``:
per run the scalars and ``wall`` (stick/slip split of the left wall, ``boundary_depth`` the
midpoint between the deepest slipping and the shallowest sticking node; ``symmetric``: the right
wall agrees), the sweeps (``sweep_*``, with ``wall`` per angle), the collapse measures, the
lambda(W) fits (``lambda_vs_W``: free exponent, ``quarter_power_fit`` with the exponent fixed
at 1/4, the fit windows) and ``figure_modes`` (quick or full, per group).
"""
from __future__ import annotations

import argparse
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

from figcache import load_cache, save_cache                            # noqa: E402
from figcommon import CACHE, FIG                                       # noqa: E402
from figcompute import COMPUTE                                         # noqa: E402
from figplots import plot_group                                        # noqa: E402
from figrecords import RECORDS, json_ready, old_record, write_record   # noqa: E402

GROUPS = {"fig2": ("fig2",), "fig3": ("fig3",), "fig45": ("fig4", "fig5")}
TIMING_NAMES = {"fig2": "fig2", "fig3": "fig3", "fig45": "fig4,fig5"}
SPLIT = {"fig2": {"fig2a": ("26.1",), "fig2b": ("28.0",)},
         "fig3": {"fig3a": ("4.4", "15"), "fig3b": ("40", "91")},
         "fig45": {"fig45a": (0, 2), "fig45b": (1, 2)}}
"""Groups computed in parts under ``mpiexec`` (each part a work unit of its own, merged into
the group's cache afterwards, :func:`merge_tree`): fig2 by angle, fig3's four independent
flow-rate controls in pairs, and fig4/fig5's sweeps in two blocks of angles each
(``ngfpetsc.parallel.blocks``, the rule of ``sweep.ranks_per_point``: every block a chain of
warm starts in order, its first angle cold). Whole, fig2 was the longest unit (152 s of a
219 s run on two ranks); split, the parts take 45 to 73 s (docs/validation.md)."""


def make_group(group: str, replot: bool, quick: bool) -> tuple[dict | None, float]:
    """The cache of one group (computed, or loaded with --replot) and the compute time."""
    if replot:
        c = load_cache(group)
        if c is None:
            print(f"{group}: no cache ({CACHE / (group + '.npz')}); run without --replot first",
                  flush=True)
        return c, 0.0
    t1 = time.perf_counter()
    c = dict(COMPUTE[group](quick), mode="quick" if quick else "full")
    seconds = round(time.perf_counter() - t1, 1)
    save_cache(group, c)
    return c, seconds


PART_OF = {part: (group, targets) for group, parts in SPLIT.items()
           for part, targets in parts.items()}


def work_units(groups: list[str]) -> list[str]:
    """The groups, with those of :data:`SPLIT` replaced by their parts."""
    return [u for g in groups for u in SPLIT.get(g, {g: None})]


def unit_weight(unit: str, cost: dict) -> float:
    """The last whole run's compute time of a unit (a part: its own, else its share of the
    group's)."""
    if unit in cost.get("parts", {}):
        return float(cost["parts"][unit])
    if unit in PART_OF:
        n = len(SPLIT[PART_OF[unit][0]])
        return float(cost.get(TIMING_NAMES[PART_OF[unit][0]], n)) / n
    return float(cost.get(TIMING_NAMES[unit], 1.0))


def compute_unit(unit: str, quick: bool, comm) -> dict:
    if unit in PART_OF:
        group, targets = PART_OF[unit]
        return COMPUTE[group](quick, comm=comm, targets=targets)
    return COMPUTE[unit](quick, comm=comm)


def merge_tree(parts: list):
    """One cache from its parts' caches, in part order: dicts merged key by key, lists of
    dicts (a sweep's rows) concatenated, anything else (a spacing, the list of widths) taken
    from the first part that has it."""
    first = parts[0]
    if isinstance(first, dict):
        keys = list(dict.fromkeys(k for p in parts for k in p))
        return {k: merge_tree([p[k] for p in parts if k in p]) for k in keys}
    if isinstance(first, list) and any(isinstance(r, dict) for p in parts for r in p):
        return [r for p in parts for r in p]
    return first


def merge_parts(done: dict) -> dict:
    """On rank 0, after every rank: each split group's cache from its parts' caches
    (:func:`merge_tree`), its compute time the sum of theirs."""
    for group, parts in SPLIT.items():
        if not all(p in done for p in parts):
            continue
        save_cache(group, merge_tree([load_cache(p) for p in parts]))
        done.setdefault("parts", {}).update({p: done[p] for p in parts})
        done[group] = round(sum(done.pop(p) for p in parts), 1)
    return done


def share(groups: list[str], ranks: int) -> list[list[str]]:
    """The work units of each rank: longest first, each to the rank with the least work so far
    (the last whole run's times from figures.json; equal weights without one).

    >>> share(["fig2", "fig3", "fig45"], 2)      # doctest: +SKIP
    [['fig2', 'fig3b'], ['fig45', 'fig3a']]
    """
    cost = old_record().get("timing_s", {})
    groups = work_units(groups)
    weight = {g: unit_weight(g, cost) for g in groups}
    load, out = [0.0] * ranks, [[] for _ in range(ranks)]
    for g in sorted(groups, key=weight.get, reverse=True):
        k = load.index(min(load))
        out[k].append(g)
        load[k] += weight[g]
    return out


def compute_in_parallel(groups: list[str], quick: bool) -> dict | None:
    """Under ``mpiexec -n N``: every rank computes its share of the work units (:func:`share`;
    the groups, :data:`SPLIT` ones in parts) on its own communicator and writes their caches;
    returns {group: compute seconds} on rank 0, the parts merged (None elsewhere). A rank's
    failure is raised on rank 0 with its message."""
    from mpi4py import MPI
    from petsc4py import PETSc
    world = MPI.COMM_WORLD
    mine = share(groups, world.Get_size())[world.Get_rank()]
    done, error = {}, None
    for group in mine:
        name = TIMING_NAMES.get(group, group)
        print(f"{name}: started on rank {world.Get_rank()}", flush=True)
        t1 = time.perf_counter()
        try:
            c = dict(compute_unit(group, quick, PETSc.COMM_SELF), mode="quick" if quick else "full")
        except KeyboardInterrupt:
            raise
        except Exception as exc:               # reported by rank 0, after the others finish
            error = f"{group} (rank {world.Get_rank()}): {type(exc).__name__}: {exc}"
            break
        save_cache(group, c)
        done[group] = round(time.perf_counter() - t1, 1)
        print(f"{name}: computed ({done[group]:.0f} s)", flush=True)
    results = world.gather((done, error), root=0)
    if world.Get_rank() != 0:
        return None
    errors = [e for _, e in results if e]
    if errors:
        raise RuntimeError("; ".join(errors))
    return merge_parts({g: s for d, _ in results for g, s in d.items()})


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", default="fig2,fig3,fig4,fig5")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--replot", action="store_true",
                    help="redraw from runs/paper/results/figures_cache/ without solving")
    a = ap.parse_args()
    import matplotlib
    matplotlib.use("Agg")
    FIG.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    todo = set(a.only.split(","))
    from mpi4py import MPI
    ranks = MPI.COMM_WORLD.Get_size()
    timing = {"mode": "quick" if a.quick else "full", "ranks": ranks}
    computed = None
    if ranks > 1 and not a.replot:       # the groups side by side, then plotted on rank 0
        computed = compute_in_parallel([g for g, figs in GROUPS.items() if todo & set(figs)],
                                       a.quick)
        if computed is None:
            return
    whole = todo >= {"fig2", "fig3", "fig4", "fig5"}
    # wall time per figure group (one process, this machine); a partial run (--only) keeps
    # the record of the last whole run and files its own times apart; --replot keeps both
    record: dict = {} if a.replot else {"timing_s" if whole else "timing_s_partial": timing}
    modes = old_record().get("figure_modes", {})
    for group, figs in GROUPS.items():
        if not todo & set(figs):
            continue
        print(f"{TIMING_NAMES[group]}: {'replotting' if a.replot else 'started'}", flush=True)
        c, seconds = make_group(group, a.replot or computed is not None, a.quick)
        if computed is not None:
            seconds = computed[group]
        if c is None:
            continue
        rec = json_ready(RECORDS[group](c))
        plot_group(group, c, rec)
        record.update(rec)
        modes[TIMING_NAMES[group]] = c.get("mode")
        record["figure_modes"] = modes
        if not a.replot:
            timing[TIMING_NAMES[group]] = seconds      # compute time (its rank's, in parallel)
            if computed is not None and "parts" in computed:   # the next run's shares
                timing["parts"] = computed["parts"]
        write_record(record)            # after every group: a later failure keeps what was made
        print(f"{TIMING_NAMES[group]}: done (total {time.perf_counter() - t0:.0f} s)", flush=True)
    if whole and not a.replot:
        timing["total"] = round(time.perf_counter() - t0, 1)
        write_record(record)
    print(f"figures written to {FIG} in {time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    from ngfpetsc import interrupt
    # Ctrl-C stops at the next Newton step (the files written stay whole)
    interrupt.run_script(main, "the figures and caches written so far are complete")
