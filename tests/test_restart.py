"""Starting from an earlier run's results (``--initial DIR``, ``solver.initial``)."""
import pytest

from conftest import read_summary, run_cli, scene
from ngfpetsc import restart
from ngfpetsc.output import write_results
from ngfpetsc.scene import SceneError
from ngfpetsc.solver import solve


def saved(sc, directory):
    """Solve ``sc`` cold, write its results to ``directory``; returns (solution, SavedRun)."""
    sol = solve(sc, verbose=False)
    write_results(sol, directory, plot=False)
    return sol, restart.read(directory)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    """W = 6, H = 8 at 28 deg on 0.25 d (cold) and its saved results."""
    return saved(scene(W=6.0, H=8.0, spacing=0.25), tmp_path_factory.mktemp("base"))


def test_the_same_scene_restarts_from_its_own_result(base):
    cold, start = base
    sol = solve(scene(W=6.0, H=8.0, spacing=0.25), verbose=False, initial=start)
    assert sol.converged
    assert sol.snes_its_total <= 3
    assert sol.flow_rate() == pytest.approx(cold.flow_rate(), rel=1e-8)


def test_a_neighbouring_angle_starts_closer_than_cold(tmp_path, base):
    cold, _ = base
    _, start = saved(scene(W=6.0, H=8.0, spacing=0.25, theta=27.5), tmp_path)
    sol = solve(scene(W=6.0, H=8.0, spacing=0.25), verbose=False, initial=start)
    assert sol.converged
    assert sol.snes_its_total < cold.snes_its_total
    # both converged to pointwise 1e-9: Q* agrees to that order
    assert sol.flow_rate() == pytest.approx(cold.flow_rate(), rel=1e-7)


def test_another_spacing_is_interpolated_like_a_sequence_level(tmp_path, base):
    cold, _ = base
    _, start = saved(scene(W=6.0, H=8.0, spacing=0.5), tmp_path)
    sol = solve(scene(W=6.0, H=8.0, spacing=0.25), verbose=False, initial=start)
    assert sol.converged
    # no coarse levels: the second-order equations straight from the interpolated start
    assert [lv["spacing"] for lv in sol.levels] == [[0.25, 0.25]]
    assert sol.snes_its_total < cold.snes_its_total
    assert sol.flow_rate() == pytest.approx(cold.flow_rate(), rel=1e-7)


def test_a_dynamic_run_continues_its_time_integration(tmp_path):
    def dynamic(t_end):
        return scene(W=6.0, H=8.0, spacing=0.5, effects={"form": "dynamic", "t_end": t_end})
    short = solve(dynamic(2.0), verbose=False)
    assert not short.converged and short.dynamic["reached_t_end"]   # a transient at 2 t_0
    write_results(short, tmp_path / "short", plot=False)
    assert (tmp_path / "short" / "fields.h5").is_file()             # its state is kept
    more = solve(dynamic(1000.0), verbose=False, initial=restart.read(tmp_path / "short"))
    assert more.converged, more.reason
    assert more.snes_its_total == 0                                 # no steady solve first
    assert more.dynamic["t_total_over_t0"] == pytest.approx(1002.0)
    assert more.dynamic["steady_form"]["Q_star"] == pytest.approx(
        short.dynamic["steady_form"]["Q_star"], rel=1e-12)
    whole = solve(dynamic(1000.0), verbose=False)
    # two relaxed states of the same equations, each to BDF's tolerance (1e-4 per step,
    # rates below 1e-6 at the end): the same steady state to about 1e-5
    assert more.flow_rate() == pytest.approx(whole.flow_rate(), rel=1e-5)


def test_a_start_must_have_the_scenes_width_and_depth(base):
    _, start = base
    with pytest.raises(SceneError, match="solver.initial.*W = 6.*W = 8"):
        solve(scene(W=8.0, H=8.0, spacing=0.25), verbose=False, initial=start)
    with pytest.raises(SceneError, match="solver.initial.*H = 8.*H = 6"):
        solve(scene(W=6.0, H=6.0, spacing=0.25), verbose=False, initial=start)


def test_the_command_line_starts_from_a_directory(tmp_path, small_scene):
    a, b = tmp_path / "a", tmp_path / "b"
    assert run_cli(["run", str(small_scene), "--out", str(a), "--no-plot"]).returncode == 0
    r = run_cli(["run", str(small_scene), "--out", str(b), "--no-plot", "--initial", str(a)])
    assert r.returncode == 0, r.stderr
    s = read_summary(b)
    assert s["scene"]["solver"]["initial"] == str(a.resolve())
    assert s["solver"]["snes_its_total"] <= 3
    assert s["Q_star"] == pytest.approx(read_summary(a)["Q_star"], rel=1e-8)


@pytest.mark.parametrize("why, args, said", [
    ("missing", ["--initial", "nowhere"], "is not a directory"),
    ("wrong width", ["--initial", "{a}", "--set", "geometry.W=7"], "W = 6"),
    ("a sweep", ["--initial", "{a}", "--set", "sweep.key=control.theta_deg",
                 "--set", "sweep.values=[27, 28]"], "single run"),
])
def test_a_bad_start_is_refused_in_one_line(tmp_path, small_scene, why, args, said):
    a = tmp_path / "a"
    if "{a}" in args:
        assert run_cli(["run", str(small_scene), "--out", str(a), "--no-plot"]).returncode == 0
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "b"), "--no-plot",
                 *[x.format(a=a) for x in args]], cwd=tmp_path)
    assert r.returncode == 2, (why, r.stdout, r.stderr)
    assert "solver.initial" in r.stderr and said in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


PEAK_CHECK = """
import json, os, sys
import numpy as np
from conftest import scene
from ngfpetsc import output
from ngfpetsc.solver import solve

def resident_mib():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20

sol = solve(scene(W=4.0, H=5.0, spacing=0.5, theta=28.0), verbose=False)
before = output.peak_rss_mib()
write_fields = output.write_fields
def heavy_write(*args, **kw):
    # 300 MiB above the peak so far (which, started by subprocess, began at the launcher's peak)
    block = np.ones(int((max(before - resident_mib(), 0.0) + 300) * 2**20) // 8)
    write_fields(*args, **kw)
    return float(block[-1])
output.write_fields = heavy_write
output.write_results(sol, sys.argv[1], plot=False)
with open(sys.argv[1] + "/summary.json") as f:
    peak = json.load(f)["solver"]["peak_rss_mb_per_rank"]
print(json.dumps({"before": before, "peak": peak}))
"""


def test_the_recorded_peak_memory_includes_the_writing_of_the_files(tmp_path):
    """summary.json's ``peak_rss_mb_per_rank`` is the peak up to its own writing: the gathered
    fields and the files count (W = 142, 0.125 d on 2 ranks: 1472 MiB at exit on the writing
    rank where the record said 1460, taken before the gather). Here writing the fields holds
    300 MiB more than the process's peak so far (sized from its resident size,
    /proc/self/statm), and the record must be 200 MiB above that peak (a margin). In a process
    of its own, whose peak so far is small: a process started by ``subprocess`` begins with its
    launcher's peak (the suite's, 505 MiB, in the fresh-clone CI), and within the suite's own
    process a version of this test once fell 60 MiB short, unexplained."""
    import json
    import subprocess
    import sys
    from conftest import ROOT, cli_env
    r = subprocess.run([sys.executable, "-c", PEAK_CHECK, str(tmp_path / "o")],
                       cwd=ROOT / "tests", env=cli_env(), capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    seen = json.loads(r.stdout.strip().splitlines()[-1])
    assert seen["peak"] >= seen["before"] + 200, seen
