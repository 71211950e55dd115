"""The memory estimate made before a run (bayesgran.inference.memory; issue 16, hole 8):
the count of stored values against a hand-built model, the closed form of the estimate,
and the refusal by `run` and `compare` (one line, exit 2, nothing written)."""

from __future__ import annotations

import importlib
from pathlib import Path

import pymc as pm
import pytest

from bayesgran.cli import main
from bayesgran.errors import SceneError
from bayesgran.inference import memory
from bayesgran.inference.calibrate import PREDICTIVE_DRAWS
from bayesgran.inference.sampler import SamplerSettings

ROOT = Path(__file__).resolve().parents[1]
CALIBRATE = importlib.import_module("bayesgran.inference.calibrate")
COMPARE = importlib.import_module("bayesgran.inference.compare")


def _model():
    with pm.Model() as model:
        x = pm.Normal("x", 0.0, 1.0, shape=3)
        s = pm.HalfNormal("s", 1.0)                 # sampled as s_log__
        pm.Deterministic("twice", 2.0 * x)
        pm.Normal("y", x.sum(), s, observed=[0.1, 0.2, 0.3, 0.4, 0.5])
    return model


def test_values_per_draw_counts_free_sampled_deterministic_and_pointwise_terms():
    # free x (3) and s (1), as sampled x (3) and s_log__ (1), twice (3), y's 5 terms
    assert memory.values_per_draw(_model()) == (3 + 1 + 3 + 1 + 3 + 5 + memory.SAMPLE_STATS, 5)


def test_run_bytes_is_the_closed_form():
    per_draw = 16 + memory.SAMPLE_STATS
    expected = (memory.BASELINE_BYTES
                + 8 * (memory.PEAK_COPIES * 4 * 1000 * per_draw + PREDICTIVE_DRAWS * 5))
    assert memory.run_bytes([_model()], 4, 1000) == expected
    assert memory.run_bytes([_model(), _model()], 4, 1000) == (
        2 * expected - memory.BASELINE_BYTES)


def test_check_memory_refuses_above_the_memory_available(monkeypatch):
    sampler = SamplerSettings(draws=10**9, tune=10, chains=4, cores=1)
    with pytest.raises(SceneError) as info:
        memory.check_memory([_model()], sampler, "s.toml")
    assert info.value.key == "sampler.draws"
    assert "4 chains x 1000000000 draws x 32 values x 8 bytes x 3 copies" in str(info.value)
    assert "pass --force to run anyway" in str(info.value)
    assert memory.check_memory([_model()], sampler, force=True) > 2**40
    monkeypatch.setattr(memory, "available_bytes", lambda: None)  # unknown: no refusal
    assert memory.check_memory([_model()], sampler) > 2**40
    assert memory.size_text(3 * 2**30) == "3 GiB" and memory.size_text(2**41) == "2 TiB"
    assert memory.size_text(5 * 2**20) == "5 MiB"


@pytest.fixture
def huge_demo(tmp_path, monkeypatch):
    """The demo scene with draws = 1000000000 (8 GB resident within 77 s before), in a
    folder of its own; sampling would fail loudly."""
    text = (ROOT / "models" / "demo.toml").read_text(encoding="utf-8")
    text = text.replace("../data/", f"{(ROOT / 'data').as_posix()}/")
    scene = tmp_path / "huge.toml"
    scene.write_text(text.replace("draws = 1000\n", "draws = 1000000000\n"), encoding="utf-8")

    def refuse(*args, **kwargs):
        raise AssertionError("sampled")
    for module in (CALIBRATE, COMPARE):
        monkeypatch.setattr(module, "calibrate", refuse)
    monkeypatch.setattr(COMPARE, "compare_models", refuse)
    monkeypatch.chdir(tmp_path)
    return scene


@pytest.mark.parametrize("command", [["run"], ["compare", "--models", "tong,ggsm"]],
                         ids=["run", "compare"])
def test_a_run_that_cannot_fit_in_memory_is_refused_before_anything_is_written(
        tmp_path, capsys, huge_demo, command):
    before = sorted(tmp_path.rglob("*"))
    out = ["--out", str(tmp_path / "out")] if command == ["run"] else []
    assert main([command[0], str(huge_demo), *command[1:], *out]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "key 'sampler.draws': this run needs about" in err[0], err
    assert "TiB of memory" in err[0] and "pass --force to run anyway" in err[0]
    assert sorted(tmp_path.rglob("*")) == before
    with pytest.raises(AssertionError, match="sampled"):  # --force passes the check
        main([command[0], str(huge_demo), *command[1:], *out, "--force"])


def test_validate_states_the_estimate(capsys, huge_demo):
    assert main(["validate", str(huge_demo)]) == 0
    assert "peak memory about 8.03 TiB of " in capsys.readouterr().out
