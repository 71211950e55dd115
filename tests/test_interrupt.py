"""Interrupted and killed runs (bayesgran.interrupt, the run marker of
bayesgran.inference.store, bayesgran.cli): an earlier result survives byte for byte, the
draws so far go to a partial file marked as such, which ``bayesgran report`` reports
with a banner; a killed run leaves its marker and the next run says so.

The end-to-end tests start ``bayesgran run`` in a process of its own on a one-curve PSD
scene with far more draws than it will make, and signal it once it samples.
"""

from __future__ import annotations

import importlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bayesgran.cli import main
from bayesgran.errors import SimulationError
from bayesgran.inference.store import (RunInProgressError, close_run, marker_path,
                                       open_run, partial_path, read_marker, read_netcdf)
from bayesgran.interrupt import interrupted, interruptible, stop_sampling
from bayesgran.provenance import provenance, read_provenance, sha256_file
from bayesgran.scene import load_scene

CALIBRATE = importlib.import_module("bayesgran.inference.calibrate")
COKE = (Path(__file__).resolve().parent / "data" / "coke_compression.csv").resolve()
EARLIER = b"an earlier result: must come through byte for byte\x00\x01"
DRAWS = 100_000  # never reached: each run is stopped while it samples


def write_scene(folder: Path, draws: int = DRAWS, tune: int = 10, chains: int = 2,
                name: str = "scene.toml") -> Path:
    path = folder / name
    path.write_text(f'[scene]\nname = "coke_interrupt"\n[data]\npath = "{COKE.as_posix()}"\n'
                    'samples = ["s5000"]\n'
                    f"[sampler]\ndraws = {draws}\ntune = {tune}\nchains = {chains}\n"
                    "cores = 1\nrandom_seed = 5\n", encoding="utf-8")
    return path


@pytest.fixture
def start_run():
    """Start ``bayesgran run`` on a scene in a process of its own (stderr to a log);
    a process still running when the test ends is killed."""
    procs = []

    def start(scene: Path, out: Path, log: Path) -> subprocess.Popen:
        env = {k: v for k, v in os.environ.items() if k != "PYTHONWARNINGS"}
        with open(log, "w", encoding="utf-8") as err:
            procs.append(subprocess.Popen(
                [sys.executable, "-m", "bayesgran.cli", "run", str(scene), "--out", str(out),
                 "--force", "--quiet", "--no-report"],
                stdout=subprocess.DEVNULL, stderr=err, cwd=out.parent, env=env))
        return procs[-1]

    yield start
    for proc in procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def wait_until_sampling(proc: subprocess.Popen, out: Path, log: Path, timeout=300) -> None:
    """Until the run's marker is there and PyMC has started the chains (plus 2 s: tuning
    is 10 steps, so some draws are kept)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            pytest.fail(f"the run ended early ({proc.returncode}): {log.read_text()}")
        if (marker_path(out / "posterior.nc").exists()
                and "Sequential sampling" in log.read_text(encoding="utf-8")):
            time.sleep(2.0)
            return
        time.sleep(0.2)
    proc.kill()
    pytest.fail(f"the run did not start sampling in {timeout} s: {log.read_text()}")


@pytest.fixture
def earlier(tmp_path) -> Path:
    out = tmp_path / "out"
    out.mkdir()
    (out / "posterior.nc").write_bytes(EARLIER)
    return out


# --- signals ------------------------------------------------------------------------------

def test_signals_become_keyboard_interrupt_and_are_remembered():
    before = signal.getsignal(signal.SIGTERM)
    with interruptible():
        assert interrupted() is None
        stop_sampling(trace=None, draw=None)  # not interrupted: sampling goes on
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)  # the handler runs at the next bytecode
        stop = interrupted()
        assert stop.signal == "SIGTERM" and stop.exit_code == 143
        assert stop.at_utc.endswith("Z") and str(stop) == f"{stop.at_utc} by SIGTERM"
        with pytest.raises(KeyboardInterrupt):
            stop_sampling(trace=None, draw=None)  # every later chain stops
    assert interrupted() is None
    assert signal.getsignal(signal.SIGTERM) is before


# --- the run marker -----------------------------------------------------------------------

def test_marker_says_who_runs_and_goes_once_the_result_is_there(tmp_path):
    scene = write_scene(tmp_path)
    result = tmp_path / "out" / "posterior.nc"
    prov = provenance(load_scene(scene))
    assert open_run(result, prov) is None
    marker = read_marker(result)
    assert marker_path(result).name == "posterior.nc.running"
    assert marker["state"] == "running" and marker["pid"] == os.getpid()
    assert marker["host"] == socket.gethostname()
    assert marker["started_utc"] == prov["started_utc"]
    assert marker["scene_sha256"] == sha256_file(scene)
    close_run(result, "interrupted", "partial result in posterior.partial.nc")
    marker = read_marker(result)
    assert marker["state"] == "interrupted" and marker["ended_utc"].endswith("Z")
    close_run(result, "complete")
    assert not marker_path(result).exists()
    assert partial_path(result).name == "posterior.partial.nc"


def _marker_of(tmp_path: Path, pid: int) -> Path:
    result = tmp_path / "out" / "posterior.nc"
    result.parent.mkdir(exist_ok=True)
    marker_path(result).write_text(json.dumps(
        {"state": "running", "pid": pid, "host": socket.gethostname(),
         "started_utc": "2025-05-01T12:00:00Z", "scene_file": "old.toml"}), encoding="utf-8")
    return result


def test_a_live_run_is_not_overrun_without_force(tmp_path, capsys, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("sampled although another run holds the folder")

    monkeypatch.setattr(CALIBRATE, "calibrate", refuse)
    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        result = _marker_of(tmp_path, other.pid)
        with pytest.raises(RunInProgressError, match=f"pid {other.pid}"):
            open_run(result, {})
        code = main(["run", str(write_scene(tmp_path)), "--out", str(result.parent)])
        assert code == 3
        assert f"pid {other.pid}" in capsys.readouterr().err
        assert read_marker(result)["pid"] == other.pid
        note = open_run(result, {}, force=True)
        assert f"pid {other.pid}" in note and read_marker(result)["pid"] == os.getpid()
    finally:
        other.kill()
        other.wait()


def test_the_marker_of_a_dead_process_is_reported_and_replaced(tmp_path):
    gone = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    result = _marker_of(tmp_path, int(gone.stdout))
    note = open_run(result, {})
    assert "did not finish" in note and f"pid {int(gone.stdout)}" in note
    assert "2025-05-01T12:00:00Z" in note
    assert read_marker(result)["pid"] == os.getpid()


def test_a_failed_run_says_so_in_its_marker(tmp_path, capsys, monkeypatch, earlier):
    def fail(*args, **kwargs):
        raise SimulationError("the solver did not converge")

    monkeypatch.setattr(CALIBRATE, "calibrate", fail)
    assert main(["run", str(write_scene(tmp_path)), "--out", str(earlier), "--force"]) == 2
    marker = read_marker(earlier / "posterior.nc")
    assert marker["state"] == "failed" and "did not converge" in marker["note"]
    assert (earlier / "posterior.nc").read_bytes() == EARLIER


def test_keyboard_interrupt_outside_sampling_exits_130(tmp_path, capsys, monkeypatch, earlier):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(CALIBRATE, "calibrate", interrupt)
    assert main(["run", str(write_scene(tmp_path)), "--out", str(earlier), "--force"]) == 130
    assert read_marker(earlier / "posterior.nc")["state"] == "interrupted"
    assert (earlier / "posterior.nc").read_bytes() == EARLIER
    assert not partial_path(earlier / "posterior.nc").exists()


# --- end to end ---------------------------------------------------------------------------

@pytest.mark.slow
@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)],
                         ids=["SIGINT", "SIGTERM"])
def test_interrupted_run_keeps_the_earlier_result_and_marks_the_partial_one(
        tmp_path, earlier, capsys, start_run, signum, code):
    scene, log = write_scene(tmp_path), tmp_path / "run.log"
    proc = start_run(scene, earlier, log)
    wait_until_sampling(proc, earlier, log)
    proc.send_signal(signum)
    assert proc.wait(timeout=120) == code, log.read_text()
    name = signal.Signals(signum).name

    assert (earlier / "posterior.nc").read_bytes() == EARLIER
    assert sorted(p.name for p in earlier.iterdir()) == [
        "posterior.nc", "posterior.nc.running", "posterior.partial.nc"]  # no temp file
    marker = read_marker(earlier / "posterior.nc")
    assert marker["state"] == "interrupted" and marker["pid"] == proc.pid
    assert "posterior.partial.nc" in marker["note"] and name in marker["note"]

    partial = read_netcdf(earlier / "posterior.partial.nc")
    for group in partial.groups():
        assert int(partial[group].attrs["complete"]) == 0, group
        assert partial[group].attrs["interrupted"].endswith(f"by {name}"), group
    post = partial.posterior
    assert 0 < post.sizes["draw"] < DRAWS
    assert post.sizes["chain"] == 1  # sequential sampling did not go on with chain 2
    assert int(post.attrs["draws_planned"]) == DRAWS and int(post.attrs["chains_planned"]) == 2
    prov = read_provenance(partial)
    assert prov["scene_sha256"] == sha256_file(scene)
    assert prov["data_sha256_data"] == sha256_file(COKE)
    assert prov["seed_sampler"] == 5
    if signum != signal.SIGINT:
        return
    assert main(["report", str(earlier / "posterior.partial.nc")]) == 0
    page = (earlier / "partial" / "report.html").read_text(encoding="utf-8")
    assert (f"PARTIAL RESULT: interrupted at {post.attrs['interrupted']}, "
            f"{post.sizes['draw']} draws of {DRAWS}") in page
    assert "Provenance" in page and prov["scene_sha256"] in page
    assert prov["data_sha256_data"] in page and prov["version_pymc"] in page
    assert not (earlier / "report.html").exists()  # a complete result's report stays


@pytest.mark.slow
def test_killed_run_leaves_its_marker_and_the_next_run_says_so(tmp_path, earlier, capsys,
                                                                start_run):
    log = tmp_path / "run.log"
    proc = start_run(write_scene(tmp_path), earlier, log)
    wait_until_sampling(proc, earlier, log)
    proc.kill()
    assert proc.wait(timeout=60) == -signal.SIGKILL
    marker = read_marker(earlier / "posterior.nc")
    assert marker["state"] == "running" and marker["pid"] == proc.pid
    assert (earlier / "posterior.nc").read_bytes() == EARLIER
    assert not partial_path(earlier / "posterior.nc").exists()

    small = write_scene(tmp_path, draws=30, tune=30, chains=1, name="small.toml")
    capsys.readouterr()
    assert main(["run", str(small), "--out", str(earlier), "--force", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "did not finish" in err and f"pid {proc.pid}" in err
    assert marker["started_utc"] in err
    assert not marker_path(earlier / "posterior.nc").exists()
    result = read_netcdf(earlier / "posterior.nc")
    assert int(result.posterior.attrs["complete"]) == 1
    assert read_provenance(result)["scene_sha256"] == sha256_file(small)
    page = (earlier / "report.html").read_text(encoding="utf-8")
    assert "Provenance" in page and "PARTIAL RESULT" not in page


@pytest.mark.slow
def test_a_complete_run_removes_the_partial_result_it_supersedes(tmp_path, capsys):
    """Issue 16, hole 12: a complete run left an earlier posterior.partial.nc and its
    partial/ report beside the new result, where they read as current."""
    out = tmp_path / "out"
    (out / "partial").mkdir(parents=True)
    (out / "partial" / "report.html").write_text("old partial report")
    partial_path(out / "posterior.nc").write_bytes(b"old partial draws")
    scene = write_scene(tmp_path, draws=20, tune=10, chains=1)
    assert main(["run", str(scene), "--out", str(out), "--quiet", "--no-report"]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["posterior.nc"]
    err = capsys.readouterr().err
    assert "removed" in err and "posterior.partial.nc" in err and "superseded by" in err


def test_an_interrupt_before_any_draw_names_the_earlier_partial_file(tmp_path, capsys,
                                                                    monkeypatch):
    """Issue 16, hole 12: 'nothing written' said nothing of the earlier partial file,
    which stays."""
    import bayesgran.api as api

    class Stop:
        exit_code = 130

        def __str__(self):
            return "at 2026-12-17 by SIGINT"

    out = tmp_path / "out"
    out.mkdir()
    partial_path(out / "posterior.nc").write_bytes(b"old partial draws")
    monkeypatch.setattr(api, "_sample", lambda *a, **k: None)
    monkeypatch.setattr("bayesgran.interrupt.interrupted", lambda: Stop())
    assert main(["run", str(write_scene(tmp_path)), "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "nothing written" in err and "posterior.partial.nc is the partial result of an "\
        "earlier interrupted run" in err
    assert partial_path(out / "posterior.nc").read_bytes() == b"old partial draws"



def test_two_runs_starting_at_the_same_instant_cannot_both_claim_the_folder(tmp_path):
    """Issue 16, hole 9: the marker check and write were two steps, and two open_run calls
    at the same instant both proceeded in about a quarter of trials."""
    import multiprocessing as mp

    from _race import TRIALS, claim

    ctx = mp.get_context("spawn")      # the child imports only _race and the store
    barrier, outcomes = ctx.Barrier(2), ctx.Queue()
    procs = [ctx.Process(target=claim, args=(tmp_path, barrier, outcomes)) for _ in "ab"]
    for p in procs:
        p.start()
    got = {}
    for _ in range(2 * TRIALS):
        trial, outcome = outcomes.get(timeout=120)
        got.setdefault(trial, []).append(outcome)
    for p in procs:
        p.join(timeout=60)
    assert all(sorted(v) == ["claimed", "refused"] for v in got.values()), got
    assert len(got) == TRIALS
    assert sorted(p.name for p in (tmp_path / "t0").iterdir()) == ["posterior.nc.running"]


def test_an_interrupt_while_a_compared_model_compiles_keeps_the_main_model(tmp_path, capsys,
                                                                          monkeypatch):
    """Issue 16, hole 2: Ctrl-C while a later [compare] model compiled or tuned said
    'before any draw could be kept; nothing written' although the main model had all
    its draws. Now they go to the partial result."""
    import numpy as np

    from bayesgran._arviz import az

    compare = importlib.import_module("bayesgran.inference.compare")
    main_fit = az.from_dict(posterior={"a": np.ones((2, 30))},
                            sample_stats={"diverging": np.zeros((2, 30), bool)})
    calls = []

    def calibrate(curves, spec, sampler, source):
        calls.append(spec.model)
        if len(calls) == 1:
            return main_fit
        os.kill(os.getpid(), signal.SIGINT)      # lands while the second model compiles
        time.sleep(5)
        raise AssertionError("the interrupt did not arrive")

    monkeypatch.setattr(compare, "calibrate", calibrate)
    scene = write_scene(tmp_path)
    text = scene.read_text().replace("[sampler]", '[model]\npsd = "ggsm"\n[compare]\n'
                                     'models = ["ggsm", "tong"]\n[sampler]')
    scene.write_text(text)
    out = tmp_path / "out"
    assert main(["run", str(scene), "--out", str(out), "--quiet", "--no-report"]) == 130
    assert calls == ["ggsm", "tong"]
    err = capsys.readouterr().err
    assert "nothing written" not in err and "30 draws" in err
    partial = read_netcdf(partial_path(out / "posterior.nc"))
    assert partial.posterior.sizes["draw"] == 30 and int(partial.posterior.attrs["complete"]) == 0
    assert not (out / "posterior.nc").exists()
