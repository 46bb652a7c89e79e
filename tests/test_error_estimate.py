"""The grid-error estimate (Richardson / Roache's GCI) of the reported quantities."""
import math
import pytest

from conftest import read_summary, run_cli
from ngfpetsc.error_estimate import SAFETY_DESIGN, SAFETY_OBSERVED, plus_minus, richardson

# Richardson limits of W = 19, H = 20, 28 deg from the committed order study
# (runs/accuracy/results/order_study.md, ladder `iso` down to 1/64 d)
Q_LIMIT = 11.534345
V_MAX_LIMIT = 2.46378


def test_an_exact_second_order_sequence_gives_order_2_and_the_true_error_times_fs():
    limit, c = 3.0, 0.7
    values = [limit + c * h**2 for h in (0.125, 0.25, 0.5)]
    r = richardson(values, design=2.0)
    assert r["order_source"] == "observed" and r["order"] == pytest.approx(2.0)
    assert r["abs"] == pytest.approx(SAFETY_OBSERVED * c * 0.125**2)
    assert r["limit"] == pytest.approx(limit, abs=1e-14)
    # the same with a refinement ratio of 1.5: the order and the limit are the exact ones
    values = [limit + c * h**2 for h in (0.2, 0.3, 0.45)]
    r = richardson(values, design=2.0, ratio=1.5)
    assert r["order"] == pytest.approx(2.0) and r["limit"] == pytest.approx(limit, abs=1e-14)
    with pytest.raises(ValueError, match="ratio"):
        richardson(values, design=2.0, ratio=1.0)


def test_oscillating_or_two_grid_values_take_the_design_order_and_fs_3():
    r = richardson([1.0, 1.003, 0.995], design=2.0)       # differences of opposite sign
    assert r["order_source"] == "design" and r["order"] == 2.0
    assert r["abs"] == pytest.approx(SAFETY_DESIGN * 0.003 / 3.0)
    r = richardson([1.0, 1.003], design=1.5)
    assert r["order"] == 1.5 and r["safety_factor"] == SAFETY_DESIGN
    assert richardson([1.0, None], design=2.0) is None


def test_the_local_law_falls_back_to_order_one():
    """The local law converges at order 1.1 to 1.2 (runs/validation/results/local_grid.md):
    its velocity has kinks. With two grids, or oscillating values, its estimate took the
    non-local scheme's order 2, an error bar 3 times too small for the same difference."""
    from conftest import scene
    from ngfpetsc.error_estimate import design_order
    assert design_order(scene(effects={"rheology": "local", "local_eps": 1e-2})) == 1.0
    assert design_order(scene()) == 2.0
    assert design_order(scene(solver={"source_sqrt_P": "node"})) == 1.5


def test_plus_minus_keeps_the_digits_the_error_leaves():
    assert plus_minus(11.535185, {"abs": 6.6e-4}) == "11.5352 +- 0.0007"
    assert plus_minus(2.4626518, {"abs": 1.4e-3}) == "2.463 +- 0.001"


def test_the_paper_scene_estimate_brackets_the_true_error(tmp_path):
    r = run_cli(["run", "runs/paper/fig2_theta28.0.toml", "--out", str(tmp_path / "o"),
                 "--no-plot", "--error-estimate", "-ngf_quiet"])
    assert r.returncode == 0, r.stderr
    s = read_summary(tmp_path / "o")
    est = s["error_estimate"]
    assert est["spacings"] == [[0.125, 0.125], [0.25, 0.25], [0.5, 0.5]]
    # each coarser grid starts from the one below it: the same discrete solutions as the cold
    # solves of runs/accuracy/results/order_study.md (ladder iso: Q* at 0.25, 0.5 d)
    assert est["Q_star"]["values"][1:] == pytest.approx([11.5410804, 11.5600943], rel=1e-7)
    for key, limit in (("Q_star", Q_LIMIT), ("v_max", V_MAX_LIMIT)):
        true = abs(s[key] - limit)
        assert true / 5 <= est[key]["abs"] <= 5 * true, (key, est[key], true)
    line = next(ln for ln in r.stdout.splitlines() if "grid error" in ln)
    assert "Q* = 11.53" in line and "+-" in line


def test_no_coarser_grid_means_no_estimate(tmp_path, small_scene):
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "o"), "--no-plot",
                 "--error-estimate", "--set", "geometry.spacing=1", "--set", "geometry.W=8",
                 "-ngf_quiet"])
    assert r.returncode == 0, r.stderr
    assert "unavailable" in read_summary(tmp_path / "o")["error_estimate"]


def test_the_figures_grid_correction_recovers_an_exact_first_order_limit(monkeypatch):
    """Figs. 2 and 4 draw the local law grid-corrected (issue 25 item 8): on values exactly
    first order in h (the local law's design order) the corrected curve is the limit, for
    the sweeps' refinement ratio of 2 and for W = 142's 1.97 (H = 140 is no multiple of the
    coarse dz), and the two-grid bar is 3 times the correction."""
    import sys
    from pathlib import Path
    import numpy as np
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "runs" / "paper"))
    sys.modules.pop("figrecords", None)
    from figrecords import corrected_local_sweep, grid_corrected_local
    for (dx, dz), (dx2, dz2) in (((0.5, 0.5), (1.0, 1.0)), ((3.7368, 3.7838), (7.4737, 7.3684))):
        h1, h2 = np.sqrt(dx * dz), np.sqrt(dx2 * dz2)
        fine = [{"theta_deg": t, "Q_prime": q * (1 + 0.2 * h1), "v_max_prime": q * (1 - h1)}
                for t, q in ((28.0, 2.0), (26.0, 0.5))]
        coarse = [{"theta_deg": t, "Q_prime": q * (1 + 0.2 * h2), "v_max_prime": q * (1 - h2)}
                  for t, q in ((28.0, 2.0), (26.0, 0.5))]
        got = corrected_local_sweep({"spacing": [dx, dz], "rows": fine,
                                     "coarse": {"spacing": [dx2, dz2], "rows": coarse}})
        for row, q in zip(got["rows"], (2.0, 0.5)):
            assert row["Q_prime"] == pytest.approx(q, rel=1e-12)
            assert row["v_max_prime"] == pytest.approx(q, rel=1e-12)
            assert row["Q_prime_gci"] == pytest.approx(3 * 0.2 * q * h1, rel=1e-12)
    # fig2's profile: v = (1 + 0.2 h) z on the 2h nodes, Q* = 5 (1 + 0.2 h): corrected to
    # v = z, from the surface down to where the grids part by more than ASYMPTOTIC_DIFF
    from figrecords import ASYMPTOTIC_DIFF
    z = {h: (np.arange(int(4 / h)) + 0.5) * h for h in (0.125, 0.25, 0.5)}
    run = {"spacing": [0.125, 0.125], "scalars": {"Q_star": 5 * 1.025},
           "profiles": {"z": z[0.125], "v_wall": 1.025 * z[0.125]},
           "coarser": [{"spacing": [h, h], "scalars": {"Q_star": 5 * (1 + 0.2 * h)},
                        "profiles": {"z": z[h], "v_wall": (1 + 0.2 * h) * z[h]}}
                       for h in (0.25, 0.5)]}
    got = grid_corrected_local(run)
    assert got["grid_correction"]["order"] == pytest.approx(1.0)
    assert got["grid_correction"]["order_source"] == "observed"
    assert np.allclose(got["profiles"]["v_wall"], z[0.25], rtol=1e-12)
    assert got["grid_correction"]["Q_star_corrected"] == pytest.approx(5.0, rel=1e-12)
    parted = z[0.25] > 3.0          # below 3 d the coarse grid is 2 ASYMPTOTIC_DIFF off
    run["coarser"][0]["profiles"]["v_wall"] = np.where(
        parted, (1 + 2 * ASYMPTOTIC_DIFF) * 1.025 * z[0.25], 1.05 * z[0.25])
    got = grid_corrected_local(run)
    assert got["grid_correction"]["corrected_to_depth"] == z[0.25][~parted][-1]
    run["coarser"][0]["profiles"]["v_wall"] = 2.0 * z[0.25]      # parted at the first node
    assert grid_corrected_local(run) is None


def test_the_figures_ngf_bars_are_the_estimates_gci_and_the_coarse_grids_distance(monkeypatch):
    """Figs. 3 and 4 draw the NGF bars from ``error_estimate`` (issue 25 item 3): on values
    exactly second order in h, Q* = 100 (1 + 0.01 h^2) on h = 0.5 and 1 d, the fine value's bar
    is the GCI (F_s = 3, two grids: 3 |f_1 - f_2| / 3 = the true error times 3) scaled with Q'
    = Q* / W^(5/2), and the 1 d curve's bar at the same angle is F_s times its distance from
    the Richardson limit (here the exact 100: 3 x the true 1 d error)."""
    import sys
    from pathlib import Path
    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "runs" / "paper"))
    sys.modules.pop("figrecords", None)
    from figrecords import coarse_point, gci_abs, gci_bar
    f = [100 * (1 + 0.01 * h**2) for h in (0.5, 1.0)]
    est = {"Q_star": richardson(f, 2.0), "stick_depth": None}
    W = 142.0
    assert est["Q_star"]["limit"] == pytest.approx(100.0, rel=1e-14)
    assert gci_bar(est, "Q_prime", f[0] / W**2.5) == pytest.approx(
        3 * (f[0] - 100.0) / W**2.5, rel=1e-12)
    value, bar = coarse_point(est, "Q_prime", W)
    assert value == pytest.approx(f[1] / W**2.5, rel=1e-14)
    assert bar == pytest.approx(3 * (f[1] - 100.0) / W**2.5, rel=1e-12)
    # v'_max = v_max / W^(3/2), the same relative error as v_max
    v = [2 * (1 - 0.02 * h**2) for h in (0.5, 1.0)]
    est["v_max"] = richardson(v, 2.0)
    assert gci_bar(est, "v_max_prime", v[0] / W**1.5) == pytest.approx(
        3 * (2.0 - v[0]) / W**1.5, rel=1e-12)
    value, bar = coarse_point(est, "v_max_prime", W)
    assert (value, bar) == pytest.approx((v[1] / W**1.5, 3 * (2.0 - v[1]) / W**1.5), rel=1e-12)
    assert gci_abs(est, "Q_star") == pytest.approx(3 * 0.25, rel=1e-12)
    for missing in (None, {"unavailable": "no coarser grid"}):     # nothing is drawn
        assert math.isnan(gci_bar(missing, "Q_prime", 1.0))
        assert all(math.isnan(x) for x in coarse_point(missing, "v_max_prime", W))
    assert math.isnan(gci_abs(est, "stick_depth"))


def test_the_estimate_solves_the_coarsest_grid_first_and_starts_each_finer_one_from_it():
    """``estimate`` solves 4h cold, then 2h from the 4h solution (``coarse``), and reports the
    values in the order h, 2h, 4h."""
    from types import SimpleNamespace
    from conftest import scene
    from ngfpetsc.error_estimate import estimate
    sc = scene(W=8.0, H=8.0, spacing=0.25)
    calls = []

    def solve(s, below):
        calls.append((s.geometry.dx, None if below is None else below.dx))
        return SimpleNamespace(converged=True, reason="", dx=s.geometry.dx)

    def collect(sol):
        return {"scalars": {"Q_star": 1.0 + sol.dx**2, "v_max": 1.0, "h_flow": 1.0,
                            "lambda": 1.0}, "walls": {}}
    out = estimate(sc, {"Q_star": 1.0625, "v_max": 1.0, "h_flow": 1.0, "lambda": 1.0,
                        "stick_depth": None}, solve, collect)
    assert calls == [(1.0, None), (0.5, 1.0)]
    assert out["Q_star"]["values"] == [1.0625, 1.25, 2.0]
    assert out["Q_star"]["order"] == pytest.approx(2.0) and out["spacings"][1:] == [[0.5, 0.5],
                                                                                    [1.0, 1.0]]
