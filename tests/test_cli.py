"""Tests of the command line (bayesgran.cli): input errors end with one line on stderr,
exit code 2, and nothing written; an existing result without --force gives exit code 3.

Fast: nothing here samples (validation builds the PyMC model, which compiles nothing).
"""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bayesgran.cli import main

# the module itself (its function calibrate has the same name)
CALIBRATE = importlib.import_module("bayesgran.inference.calibrate")
COMPARE = importlib.import_module("bayesgran.inference.compare")

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "models" / "demo.toml"
SCENES = Path(__file__).resolve().parent / "data" / "scenes"
COKE = (SCENES.parent / "coke_compression.csv").resolve()

HEAD = "# bad sieve file, test fixture\n"  # line 1; the header is line 2, data from line 3

# (id, csv text, line the error is on, column named, fragment of the rule)
BAD_CSV = [
    ("non-numeric", HEAD + "size_mm,passing_pct\n0.1,10\n0.2,abc\n0.4,100\n", 4,
     "passing_pct", "'abc' is not a number"),
    ("missing value", HEAD + "size_mm,passing_pct\n0.1,10\n0.2,\n0.4,100\n", 4,
     "passing_pct", "missing value"),
    ("missing size", HEAD + "size_mm,passing_pct\n0.1,10\n,20\n0.4,100\n", 4,
     "size_mm", "missing value"),
    ("size zero", HEAD + "size_mm,passing_pct\n0,5\n0.1,10\n0.2,20\n0.4,100\n", 3,
     "size_mm", "pan row"),
    ("size negative", HEAD + "size_mm,passing_pct\n0.1,10\n-0.2,20\n0.4,100\n", 4,
     "size_mm", "must be > 0"),
    ("duplicate size", HEAD + "size_mm,passing_pct\n0.1,10\n0.2,20\n0.2,30\n0.4,100\n", 5,
     "size_mm", "duplicate size 0.2 mm"),
    ("passing above 100", HEAD + "size_mm,passing_pct\n0.1,10\n0.2,20\n0.4,101\n", 5,
     "passing_pct", "between 0 and 100"),
    ("passing decreasing", HEAD + "size_mm,passing_pct\n0.1,30\n0.2,20\n0.4,100\n", 4,
     "passing_pct", "must not decrease"),
    ("fewer than 3 sizes", HEAD + "size_mm,passing_pct\n0.1,10\n0.4,100\n", 3,
     "size_mm", "at least 3"),
    ("masses vs total_mass_g",
     HEAD + "size_mm,mass_g,total_mass_g\npan,10,500\n0.1,100,500\n0.2,200,500\n"
     "0.4,100,500\n", 3, "total_mass_g", "total_mass_g is 500 g"),
    ("micrometres in size_mm", HEAD + "size_mm,passing_pct\n600,10\n850,40\n2360,100\n", 5,
     "size_mm", "lies outside the plausible range 0.0001 to 1000 mm"),
    ("several samples, error in the second",
     HEAD + "sample,size_mm,passing_pct\nA,0.1,10\nA,0.2,20\nA,0.4,100\n"
     "B,0.1,10\nB,0.2,20\nB,0.4,100\nB,0.8,99\n", 9, "passing_pct", "must not decrease"),
]


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path, monkeypatch):
    """Run every test in its own folder, so a default output dir could not escape."""
    monkeypatch.chdir(tmp_path)


@pytest.fixture
def no_sampling(monkeypatch):
    """Make any attempt to sample fail loudly."""
    def refuse(*args, **kwargs):
        raise AssertionError("the command sampled although it should have stopped")
    monkeypatch.setattr(CALIBRATE, "calibrate", refuse)
    monkeypatch.setattr(COMPARE, "calibrate", refuse)
    monkeypatch.setattr(COMPARE, "compare_models", refuse)


def write_case(tmp_path: Path, csv_text: str, scene_extra: str = "") -> tuple[Path, Path]:
    csv_path = tmp_path / "bad_sieves.csv"
    csv_path.write_text(csv_text, encoding="utf-8")
    scene = tmp_path / "scene.toml"
    scene.write_text(f'[data]\npath = "bad_sieves.csv"\n{scene_extra}', encoding="utf-8")
    return scene, csv_path


def one_error_line(err: str) -> str:
    lines = err.splitlines()
    assert len(lines) == 1, f"stderr is not one line:\n{err}"
    assert lines[0].startswith("bayesgran: error: ")
    return lines[0]


def created(tmp_path: Path, before: set) -> set:
    return {p.relative_to(tmp_path) for p in tmp_path.rglob("*")} - before


def snapshot(tmp_path: Path) -> set:
    return {p.relative_to(tmp_path) for p in tmp_path.rglob("*")}


# --- bad sieve data -------------------------------------------------------------------------

@pytest.mark.parametrize("text, line, column, fragment", [c[1:] for c in BAD_CSV],
                         ids=[c[0] for c in BAD_CSV])
def test_run_refuses_bad_sieve_file(tmp_path, capsys, no_sampling, text, line, column,
                                    fragment):
    scene, csv_path = write_case(tmp_path, text)
    before = snapshot(tmp_path)
    out = tmp_path / "out"
    code = main(["run", str(scene), "--out", str(out)])
    captured = capsys.readouterr()
    assert code == 2
    message = one_error_line(captured.err)
    assert str(csv_path.resolve()) in message
    assert f"line {line}," in message or message.endswith(f"line {line}")
    assert f"column '{column}'" in message
    assert fragment in message
    assert not out.exists()
    assert created(tmp_path, before) == set()
    assert captured.out == ""


@pytest.mark.parametrize("command", ["validate", "compare"])
def test_other_commands_refuse_bad_sieve_file(tmp_path, capsys, no_sampling, command):
    scene, csv_path = write_case(tmp_path, BAD_CSV[0][1])
    extra = ["--models", "tong,ggsm"] if command == "compare" else []
    assert main([command, str(scene), *extra]) == 2
    message = one_error_line(capsys.readouterr().err)
    assert str(csv_path.resolve()) in message and "line 4" in message


def test_console_script_process(tmp_path):
    """The real interpreter process: non-zero exit, exactly one line on stderr, nothing else
    (no warnings from pytensor/arviz/pymc before the error)."""
    scene, csv_path = write_case(tmp_path, BAD_CSV[0][1])
    out = tmp_path / "out"
    env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
    proc = subprocess.run([sys.executable, "-m", "bayesgran.cli", "run", str(scene),
                           "--out", str(out)],
                          capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
    assert proc.returncode == 2
    message = one_error_line(proc.stderr)
    assert str(csv_path.resolve()) in message and "line 4" in message
    assert proc.stdout == ""
    assert not out.exists()


# --- bad scenes -----------------------------------------------------------------------------

def test_run_refuses_bad_scene(tmp_path, capsys, no_sampling):
    before = snapshot(tmp_path)
    scene = SCENES / "unknown_key.toml"
    code = main(["run", str(scene), "--out", str(tmp_path / "out")])
    assert code == 2
    message = one_error_line(capsys.readouterr().err)
    assert "unknown_key.toml" in message and "key 'sampler.draw'" in message
    assert created(tmp_path, before) == set()


def test_run_refuses_bad_scene_default_output(tmp_path, capsys, no_sampling):
    scene = tmp_path / "s.toml"
    scene.write_text(f'[data]\npath = "{COKE.as_posix()}"\n[likelihood]\nkind = "poisson"\n',
                     encoding="utf-8")
    before = snapshot(tmp_path)
    assert main(["run", str(scene)]) == 2  # default output dir: reports/s in the cwd
    one_error_line(capsys.readouterr().err)
    assert created(tmp_path, before) == set()


def test_run_missing_scene_file(tmp_path, capsys):
    assert main(["run", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "out")]) == 2
    message = one_error_line(capsys.readouterr().err)
    assert "missing.toml" in message
    assert not (tmp_path / "out").exists()


def test_run_missing_data_file(tmp_path, capsys):
    scene = tmp_path / "s.toml"
    scene.write_text('[data]\npath = "nowhere.csv"\n', encoding="utf-8")
    assert main(["run", str(scene), "--out", str(tmp_path / "out")]) == 2
    message = one_error_line(capsys.readouterr().err)
    assert "nowhere.csv" in message and "not found" in message
    assert not (tmp_path / "out").exists()


def test_samples_naming_a_missing_sample(tmp_path, capsys, no_sampling):
    scene = tmp_path / "s.toml"
    scene.write_text(f'[data]\npath = "{COKE.as_posix()}"\nsamples = ["s5000", "nope"]\n',
                     encoding="utf-8")
    for command in ("validate", "run"):
        assert main([command, str(scene), "--out", str(tmp_path / "out")]
                    if command == "run" else [command, str(scene)]) == 2
        message = one_error_line(capsys.readouterr().err)
        assert "s.toml" in message and "key 'data.samples'" in message and "nope" in message
    assert not (tmp_path / "out").exists()


def test_bad_prior_is_reported_against_the_scene_file(tmp_path, capsys, no_sampling):
    scene = tmp_path / "s.toml"
    scene.write_text(f'[data]\npath = "{COKE.as_posix()}"\n'
                     '[priors]\nkappa_p = { dist = "Cauchy", alpha = 0, beta = 1 }\n',
                     encoding="utf-8")
    for argv in (["validate", str(scene)], ["run", str(scene), "--out", str(tmp_path / "o")]):
        assert main(argv) == 2
        message = one_error_line(capsys.readouterr().err)
        assert message.startswith(f"bayesgran: error: {scene}, key 'priors.kappa_p'")
    assert not (tmp_path / "o").exists()


def test_data_error_found_by_the_model_is_exit_2(tmp_path, capsys, no_sampling):
    # valid file, but the scene's dmax is below a sieve with mass retained on it
    scene = tmp_path / "s.toml"
    scene.write_text(f'[data]\npath = "{COKE.as_posix()}"\n[model]\ndmax_mm = 1.0\n',
                     encoding="utf-8")
    assert main(["run", str(scene), "--out", str(tmp_path / "out")]) == 2
    message = one_error_line(capsys.readouterr().err)
    assert "coke_compression.csv" in message and "dmax" in message
    assert not (tmp_path / "out").exists()


# --- validate -------------------------------------------------------------------------------

def test_validate_demo(tmp_path, capsys, no_sampling):
    before = snapshot(tmp_path)
    assert main(["validate", str(DEMO)]) == 0
    captured = capsys.readouterr()
    assert "valid" in captured.out
    assert "1 curve(s)" in captured.out and "model tong" in captured.out
    assert captured.err == ""
    assert created(tmp_path, before) == set()


def test_validate_fixture_scene_from_another_folder(capsys, no_sampling):
    assert main(["validate", str(SCENES / "coke.toml")]) == 0
    assert "valid; 1 curve(s) from " + str(COKE) in capsys.readouterr().out


# --- existing results -----------------------------------------------------------------------

@pytest.mark.parametrize("scene", [DEMO, SCENES / "coke.toml"], ids=["demo-compare", "coke"])
def test_existing_result_without_force(tmp_path, capsys, no_sampling, scene):
    out = tmp_path / "out"
    out.mkdir()
    dummy = b"not a netcdf file, must survive\x00\x01"
    (out / "posterior.nc").write_bytes(dummy)
    start = time.perf_counter()
    code = main(["run", str(scene), "--out", str(out)])
    elapsed = time.perf_counter() - start
    assert code == 3
    message = one_error_line(capsys.readouterr().err)
    assert "posterior.nc" in message and "--force" in message
    assert (out / "posterior.nc").read_bytes() == dummy
    assert sorted(p.name for p in out.iterdir()) == ["posterior.nc"]
    assert elapsed < 10


# --- compare / report -----------------------------------------------------------------------

@pytest.mark.parametrize("models, fragment", [
    ("tong,weibull", "unknown ['weibull']"),
    ("tong", "at least two"),
    ("tong,tong", "at least two"),
])
def test_compare_bad_models(capsys, no_sampling, models, fragment):
    assert main(["compare", str(DEMO), "--models", models]) == 2
    assert fragment in one_error_line(capsys.readouterr().err)


def test_compare_needs_dirichlet_multinomial(tmp_path, capsys, no_sampling):
    scene = tmp_path / "s.toml"
    scene.write_text(f'[data]\npath = "{COKE.as_posix()}"\n[likelihood]\nkind = "normal"\n',
                     encoding="utf-8")
    assert main(["compare", str(scene), "--models", "tong,ggsm"]) == 2
    assert "key 'likelihood.kind'" in one_error_line(capsys.readouterr().err)


def test_report_missing_file(tmp_path, capsys):
    path = tmp_path / "nothing" / "posterior.nc"
    assert main(["report", str(path)]) == 2
    message = one_error_line(capsys.readouterr().err)
    assert str(path) in message
    assert not (tmp_path / "nothing").exists()


def test_report_unreadable_file(tmp_path, capsys):
    path = tmp_path / "posterior.nc"
    path.write_bytes(b"junk")
    assert main(["report", str(path)]) == 2
    assert str(path) in one_error_line(capsys.readouterr().err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["posterior.nc"]


def _file(tmp_path):
    path = tmp_path / "a_file"
    path.write_text("keep me\n")
    return path


@pytest.mark.parametrize("out, fragment", [
    (_file, "is a file"),
    (lambda tmp: _file(tmp) / "sub", "lies under"),
    (lambda tmp: Path("/dev/null"), "is not a folder"),
    (lambda tmp: Path("/sys/bayesgran_out"), "cannot write in /sys"),
], ids=["a file", "under a file", "/dev/null", "under /sys"])
def test_an_output_folder_that_cannot_be_written_is_refused_first(tmp_path, capsys, monkeypatch,
                                                                 no_sampling, out, fragment):
    """Issue 16, hole 3: run failed in open_run (FileExistsError, NotADirectoryError,
    PermissionError) after the model had been built; now one line, before it is."""
    import bayesgran.api as api

    def built(*args, **kwargs):
        raise AssertionError("the model was built before the output folder was checked")
    monkeypatch.setattr(api, "_check_model", built)
    target = out(tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["run", str(DEMO), "--out", str(target)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "output folder" in err[0] and fragment in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == before
    if (tmp_path / "a_file").exists():
        assert (tmp_path / "a_file").read_text() == "keep me\n"
    assert not Path("/sys/bayesgran_out").exists()


def _result(tmp_path, groups):
    import numpy as np
    import xarray as xr

    from bayesgran._arviz import az

    path = tmp_path / "odd.nc"
    data = {name: xr.Dataset({var: (("chain", "draw"), np.ones((2, 5))) for var in names},
                             attrs=attrs)
            for name, (names, attrs) in groups.items()}
    az.InferenceData(**data).to_netcdf(path)
    return path


@pytest.mark.parametrize("groups, fragment", [
    ({}, "no posterior group (groups: none)"),
    ({"sample_stats": (["diverging"], {})}, "no posterior group (groups: sample_stats)"),
    ({"posterior": (["lambda_p", "kappa_p"], {})}, "cannot report a psd result"),
    ({"posterior": (["foo"], {"scene_kind": "weibull"})}, "cannot report a weibull result"),
    ({"posterior": (["G0"], {"scene_kind": "triaxial"})}, "cannot report a triaxial result"),
], ids=["no groups", "no posterior", "posterior only", "unrelated", "triaxial posterior only"])
def test_report_on_a_file_that_is_not_a_complete_result(tmp_path, capsys, groups, fragment):
    """Issue 16, hole 6: AttributeError tracebacks, some leaving an empty figures/."""
    path = _result(tmp_path, groups)
    out = tmp_path / "out"
    assert main(["report", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0], err
    assert not (out / "figures").exists() and not (out / "report.html").exists()


@pytest.mark.parametrize("argv, fragment", [
    ([], "the following arguments are required: command"),
    (["run"], "bayesgran run: the following arguments are required: scene"),
    (["frobnicate"], "invalid choice: 'frobnicate'"),
    (["validate", "s.toml", "--bogus"], "unrecognized arguments: --bogus"),
], ids=["no command", "no scene", "unknown command", "unknown option"])
def test_argument_errors_are_one_line(capsys, argv, fragment):
    """Issue 16, hole 12: argparse printed its usage before the error."""
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    captured = capsys.readouterr()
    err = captured.err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("bayesgran: error: ") and fragment in err[0]
    assert err[0].endswith("-h)") and captured.out == ""


# --- magnitudes nobody measures (issue 16, holes 4 and 5) -------------------------------------

def _crushing_scene(tmp_path, rows, fmt=""):
    (tmp_path / "crush.csv").write_text("size_mm,force_N,broken\n" + rows, encoding="utf-8")
    scene = tmp_path / "scene.toml"
    scene.write_text('[scene]\nkind = "weibull"\n[data]\npath = "crush.csv"\n'
                     f'{fmt}[strength]\nd0_mm = 1.5\n', encoding="utf-8")
    return scene


def _triaxial_scene(tmp_path, q, fmt=""):
    rows = "".join(f"D100,drained,100,0.65,{e:.2f},{v},{-e / 10:.4f}\n"
                   for e, v in ((0.01, 50), (0.02, q), (0.03, 120), (0.04, 130)))
    (tmp_path / "tx.csv").write_text("test,drainage,p0_kPa,e_init,axial_strain,q_kPa,eps_v\n"
                                     + rows, encoding="utf-8")
    scene = tmp_path / "scene.toml"
    scene.write_text('[scene]\nkind = "triaxial"\n[data]\npath = "tx.csv"\n'
                     f'{fmt}[triaxial]\nfree = ["M"]\nfixed = {{ G0 = 1500.0, mu = 0.2, '
                     'lam = 0.06, N = 1.2, e_cs_ref = 0.7, a = 1.0, b = 5408.0, m = 0.5, '
                     'd0 = 1.0, n = 1.0, H0 = 0.2 }\n', encoding="utf-8")
    return scene


_GOOD_CRUSH = "1.5,40,true\n1.6,45,true\n1.4,30,true\n"


@pytest.mark.parametrize("make, fragment", [
    (lambda tmp: _crushing_scene(tmp, "1.5,1e308,true\n" + _GOOD_CRUSH),
     "line 2, column 'force_N': force 1e308 N lies outside the plausible range 0 to 1e+07 N"),
    (lambda tmp: _crushing_scene(tmp, "600,40,true\n900,45,true\n700,30,true\n"),
     "line 2: Jaeger stress 0.000111 MPa lies outside the plausible range 0.01 to 10000 MPa (from "
     "force_N / size_mm^2: sizes in micrometres"),
    (lambda tmp: _triaxial_scene(tmp, "1e300"),
     "line 3, column 'q_kPa': deviator stress 1e300 kPa lies outside the plausible range "
     "-1e+06 to 1e+06 kPa"),
], ids=["crushing force 1e308 N", "crushing sizes in um under size_mm", "q 1e300 kPa"])
def test_a_magnitude_nobody_measures_is_refused_with_its_range(tmp_path, capsys, make,
                                                               fragment):
    """A 1e308 N force ran to a degenerate posterior and a crashing report; a q of
    1e300 kPa passed validate and the run made no draw in 7 minutes; crushing sizes in
    micrometres under size_mm were accepted."""
    scene = make(tmp_path)
    before = snapshot(tmp_path)
    for command in (["validate", str(scene)], ["run", str(scene), "--out", "out"]):
        assert main(command) == 2
        err = capsys.readouterr().err
        message = err.splitlines()[0]
        assert fragment in message and "if it is right, widen the range: limits = {" in message
        assert created(tmp_path, before) == set()


def test_a_widened_range_is_a_scene_key(tmp_path, capsys):
    scene = _triaxial_scene(tmp_path, "1.5e6", "[data.format.triaxial]\n"
                            "limits = { q_kPa = [-2e6, 2e6] }\n")
    assert main(["validate", str(scene)]) == 0
    capsys.readouterr()
    scene = _crushing_scene(tmp_path, "1500,40,true\n1600,45,true\n1400,30,true\n",
                            "[data.format.crushing]\nlimits = { size_mm = [0.01, 2000], "
                            "jaeger_stress_MPa = [1e-6, 1e4] }\n")  # 1.5 m rock blocks
    assert main(["validate", str(scene)]) == 0
    capsys.readouterr()
    scene = _crushing_scene(tmp_path, _GOOD_CRUSH, "[data.format.crushing]\n"
                            "limits = { force_N = [1, 0] }\n")
    assert main(["validate", str(scene)]) == 2
    message = one_error_line(capsys.readouterr().err)
    assert "key 'data.format.crushing.limits.force_N'" in message
    assert "two finite numbers with lo < hi (got [1, 0])" in message


def test_a_data_file_that_is_not_a_table_is_not_quoted(tmp_path, capsys, no_sampling):
    """Issue 16, hole 10: a system file named as data had its first line printed."""
    scene, csv_path = write_case(tmp_path, "root:x:0:0:root:/root:/bin/bash\n"
                                           "daemon:x:1:1:daemon:/usr/sbin:/usr/sbin/nologin\n")
    before = snapshot(tmp_path)
    assert main(["run", str(scene), "--out", str(tmp_path / "out")]) == 2
    message = one_error_line(capsys.readouterr().err)
    assert message.endswith("line 1: the header has 1 column; every table has at least 2, "
                            "separated by commas")
    assert "daemon" not in message and ":x:0:0:" not in message
    assert created(tmp_path, before) == set()
