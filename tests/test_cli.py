"""The command line end to end: outputs, overrides, bad input, and 1 versus 2 ranks."""
import math

import h5py
import numpy as np
import pytest

from conftest import SMALL_SCENE, read_summary, run_cli

SUMMARY_KEYS = {"Q_star", "Q_prime", "v_max", "v_max_prime", "h_flow", "lambda", "theta_deg",
                "W", "H", "spacing", "solver", "scene", "petsc_options"}
SOLVER_KEYS = {"converged", "reason", "snes_its", "ksp_its", "wall_time_s", "n_ranks", "dofs"}


def test_run_writes_every_output(small_scene, tmp_path):
    out = tmp_path / "out"
    r = run_cli(["run", str(small_scene), "--out", str(out), "--set", "control.theta_deg=27.5"])
    assert r.returncode == 0, r.stderr
    s = read_summary(out)
    assert SUMMARY_KEYS <= s.keys() and SOLVER_KEYS <= s["solver"].keys()
    assert s["solver"]["converged"] and s["theta_deg"] == 27.5
    assert s["scene"]["control"]["theta_deg"] == 27.5
    assert math.isclose(s["Q_prime"], s["Q_star"] / 6.0**2.5)
    assert math.isclose(s["h_flow"], s["Q_star"] / s["v_max"])
    with h5py.File(out / "fields.h5") as f:
        nx, nz = f["x"].size, f["z"].size
        assert (nx, nz) == (25, 32)
        for k in ("v", "g", "mu"):
            assert f[k].shape == (nz, nx)
        assert np.all(np.isfinite(f["v"][:])) and f["g"][:].min() > 0
        for k in ("z", "v_wall", "v_center", "x", "v_surf"):
            assert k in f["profiles"]
        # v_center is v at x = W/2 = 3 d, a node of this grid
        assert np.allclose(f["profiles/v_center"][:], f["v"][:, 12])
    import meshio                     # an independent XDMF reader
    mesh = meshio.read(out / "fields.xdmf")
    assert mesh.points.shape[0] == nx * nz
    assert np.allclose(mesh.point_data["v"], np.asarray(h5py.File(out / "fields.h5")["v"]).ravel())
    with h5py.File(out / "fields_mesh.h5") as f:          # datasets under their own names
        assert sorted(f) == ["g", "mu", "points", "quads", "v"]
    import tomllib
    from ngfpetsc.scene import scene_from_dict
    with h5py.File(out / "fields.h5") as f:               # the file says what it is
        assert f.attrs["W"] == 6.0 and f.attrs["theta_deg"] == read_summary(out)["theta_deg"]
        assert list(f.attrs["spacing"]) == [0.25, 0.25]
        assert f.attrs["ngfpetsc_version"] and f.attrs["petsc_version"].startswith("3.")
        assert "sqrt(G d)" in f.attrs["units"]
        again = scene_from_dict(tomllib.loads(f.attrs["scene_toml"]))
    assert again.data == read_summary(out)["scene"]
    assert (out / "flow.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]   # no temporary leftovers


def test_petsc_options_pass_through(small_scene, tmp_path):
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "o"), "--no-plot",
                 "-snes_monitor", "-ksp_converged_reason", "-ngf_quiet"])
    assert r.returncode == 0, r.stderr
    assert "SNES Function norm" in r.stdout and "Linear solve converged" in r.stdout
    s = read_summary(tmp_path / "o")
    assert "snes_monitor" in s["petsc_options"]


def test_help_lists_application_options(small_scene, tmp_path):
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "o"), "-help"])
    assert "-ngf_pointwise_rtol" in r.stdout and "-snes_type" in r.stdout


def test_a_bad_value_of_an_application_option_stops_with_its_name(small_scene, tmp_path):
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "o"), "--no-plot",
                 "-ngf_globalization", "fast"])
    assert r.returncode == 2
    assert "-ngf_globalization: 'fast' is not one of auto, newton, ptc" in r.stderr
    assert not (tmp_path / "o").exists()


BAD = {
    "malformed TOML": ("[geometry\nW = 1", "malformed TOML"),
    "unknown key": (SMALL_SCENE.replace("[control]", "[control]\nspeed = 3"), "control.speed"),
    "negative width": (SMALL_SCENE.replace("W = 6.0", "W = -6.0"), "geometry.W"),
    "theta = 0": (SMALL_SCENE.replace("theta_deg = 28.0", "theta_deg = 0"), "control.theta_deg"),
    "theta = 95": (SMALL_SCENE.replace("theta_deg = 28.0", "theta_deg = 95"), "control.theta_deg"),
    "mu_2 <= mu_s": (SMALL_SCENE + "\n[material]\nmu_s = 0.7\n", "material.mu_2"),
    "wrong type": (SMALL_SCENE.replace("W = 6.0", 'W = "wide"'), "geometry.W"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_input_fails_with_one_line_naming_the_key(case, tmp_path):
    text, key = BAD[case]
    p = tmp_path / "bad.toml"
    p.write_text(text)
    out = tmp_path / "never"
    r = run_cli(["run", str(p), "--out", str(out)])
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0] and lines[0].startswith("ngfpetsc: error:")
    assert not out.exists()


def test_no_steady_state_is_a_clear_error(small_scene, tmp_path):
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "o"),
                 "--set", "control.theta_deg=40"])
    assert r.returncode == 4 and "no steady flow" in r.stderr
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("extra", [[], ["--set", "effects.rheology=local"]],
                         ids=["non-local", "local law (g eliminated, smoothed walls)"])
def test_two_ranks_give_the_summary_of_one(small_scene, tmp_path, extra):
    runs = {}
    for n in (1, 2):
        out = tmp_path / f"n{n}"
        r = run_cli(["run", str(small_scene), "--out", str(out), "--no-plot", "-ngf_quiet"]
                    + extra, ranks=n)
        assert r.returncode == 0, r.stderr
        runs[n] = read_summary(out)
    assert runs[2]["solver"]["n_ranks"] == 2
    for key in ("Q_star", "v_max", "h_flow", "v_max_prime"):
        assert math.isclose(runs[1][key], runs[2][key], rel_tol=1e-8), key
    with (h5py.File(tmp_path / "n1" / "fields.h5") as a,
          h5py.File(tmp_path / "n2" / "fields.h5") as b):
        va, vb = a["v"][:], b["v"][:]
        assert np.allclose(va, vb, rtol=1e-8, atol=1e-8 * va.max())
        assert np.allclose(a["g"][:], b["g"][:], rtol=1e-8)


def test_argument_order_is_free_around_the_scene():
    from ngfpetsc.cli import split_args
    _, scene, out, sets, _, petsc = split_args(
        ["run", "-snes_max_it", "5", "s.toml", "--out", "o", "-snes_monitor"])
    assert scene == "s.toml" and out == "o" and petsc == ["-snes_max_it", "5", "-snes_monitor"]
    _, scene, _, sets, _, petsc = split_args(["run", "s.toml", "--set", "control.theta_deg=27",
                                             "-ksp_type", "gmres"])
    assert (scene == "s.toml" and sets == ["control.theta_deg=27"]
            and petsc == ["-ksp_type", "gmres"])


def test_misspelt_petsc_option_is_reported(small_scene, tmp_path):
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "o"), "--no-plot",
                 "-snes_monitr", "-ksp_typ", "gmres", "-ngf_ptc_dtau0", "5", "-ngf_quiet"])
    assert r.returncode == 5, r.stderr
    line = r.stderr.strip().splitlines()
    assert len(line) == 1 and line[0].startswith("ngfpetsc: error: PETSc never read")
    assert "-snes_monitr" in line[0] and "-ksp_typ gmres" in line[0]
    assert "ngf_ptc_dtau0" not in line[0]                 # ours count as read
    assert (tmp_path / "o" / "summary.json").is_file()    # the run itself is complete
    assert "Option Table" not in r.stdout                 # no PETSc table unless asked
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "o"), "--no-plot",
                 "-snes_monitr", "-ngf_allow_unused", "-ngf_quiet"])
    assert r.returncode == 0 and "warning: PETSc never read -snes_monitr" in r.stderr


def test_petsc_options_that_are_read_leave_no_report(small_scene, tmp_path):
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "o"), "--no-plot",
                 "-snes_monitor", "-ksp_type", "gmres", "-ngf_quiet"])
    assert r.returncode == 0, r.stderr
    assert "never read" not in r.stderr and "Option Table entries" not in r.stdout
    r = run_cli(["run", str(small_scene), "--out", str(tmp_path / "o"), "--no-plot",
                 "-log_view", "-options_left", "-ngf_quiet"])     # read only at exit
    assert r.returncode == 0 and "never read" not in r.stderr, r.stderr


def test_unresolved_grid_fails_with_the_reason_and_no_fields(small_scene, tmp_path):
    # A 2 d grid for A = 0.48: the fluidity's boundary layers fall inside one cell. A failed
    # solve there must end with exit 3, name the worst row and this cause, and write no
    # fields. (Since the centre-drag column guess this grid converges in 10 Newton steps, so
    # the failure is forced by the iteration cap; the message must still name the grid.)
    out = tmp_path / "o"
    r = run_cli(["run", str(small_scene), "--out", str(out), "--no-plot", "-ngf_quiet",
                 "--set", "geometry.W=20", "--set", "geometry.H=20", "--set",
                 "geometry.spacing=2.0", "--set", "control.theta_deg=28", "-ngf_max_it", "2",
                 "-ngf_continuation", "none"])
    assert r.returncode == 3
    assert "worst row:" in r.stderr and "non-local length A d = 0.48 d" in r.stderr
    s = read_summary(out)
    assert s["solver"]["converged"] is False and s["Q_star"] is None
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]


def test_a_reused_directory_holds_only_this_runs_outputs(small_scene, tmp_path):
    """Issue: --no-plot into an earlier run's directory left its flow.png beside the new
    summary (a theta 28 picture beside a theta 30 summary)."""
    out = tmp_path / "out"
    assert run_cli(["run", str(small_scene), "--out", str(out)]).returncode == 0
    assert (out / "flow.png").exists()
    r = run_cli(["run", str(small_scene), "--out", str(out), "--no-plot",
                 "--set", "control.theta_deg=27.0"])
    assert r.returncode == 0, r.stderr
    assert not (out / "flow.png").exists()
    assert read_summary(out)["theta_deg"] == 27.0
    assert f"wrote {out.resolve()}/" in r.stdout           # absolute path


def test_set_on_a_scene_with_a_fixed_output_dir_warns(tmp_path):
    scene_file = tmp_path / "s.toml"
    scene_file.write_text(SMALL_SCENE + '\n[output]\ndir = "fixed"\n')
    r = run_cli(["run", str(scene_file), "--no-plot", "--set", "control.theta_deg=27.0"],
                cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "warning: --set changed the scene, but its output.dir is fixed" in r.stderr
    assert str((tmp_path / "fixed").resolve()) in r.stderr
    assert read_summary(tmp_path / "fixed")["theta_deg"] == 27.0


def test_unknown_flags_options_and_a_second_scene_are_refused_before_the_solve(small_scene,
                                                                                tmp_path):
    """Issue: --outdir x went to PETSc (results landed elsewhere), -ngf_quite ran the whole
    solve, and a second scene file was silently ignored; each is now exit 2 before anything
    is built, with a suggestion where one is close."""
    out = tmp_path / "o"
    cases = [(["--outdir", str(out)], "unknown flag '--outdir' (did you mean '--out'?)"),
             (["-ngf_quite"], "unknown option '-ngf_quite' (did you mean '-ngf_quiet'?)"),
             ([str(small_scene)], "a second scene file")]
    for extra, message in cases:
        r = run_cli(["run", str(small_scene), "--out", str(out), *extra])
        assert r.returncode == 2 and message in r.stderr, (extra, r.stderr)
        assert not out.exists()


def test_version_names_the_code_and_its_libraries():
    r = run_cli(["--version"])
    assert r.returncode == 0
    from petsc4py import PETSc
    petsc = ".".join(str(v) for v in PETSc.Sys.getVersion())
    assert r.stdout.startswith("ngfpetsc ") and f"PETSc {petsc}" in r.stdout
    assert "petsc4py" in r.stdout and "mpi4py" in r.stdout and "numpy" in r.stdout


def test_option_values_are_checked_like_scene_keys(small_scene, tmp_path):
    """Issue: -ngf_pointwise_rtol -1 ran 403 Newton steps and blamed the grid; -ksp_type foo
    ended in a 20-line traceback with exit 1. Both are one error line, exit 2."""
    out = tmp_path / "o"
    r = run_cli(["run", str(small_scene), "--out", str(out), "-ngf_pointwise_rtol", "-1"])
    assert r.returncode == 2 and "-ngf_pointwise_rtol: must be > 0 (got -1)" in r.stderr
    r = run_cli(["run", str(small_scene), "--out", str(out), "-ksp_type", "foo"])
    assert r.returncode == 2, r.stderr
    assert "Unable to find requested KSP type foo" in r.stderr and "Traceback" not in r.stderr
    assert not (out / "summary.json").exists()
