"""Tests of bayesgran.provenance: the data hashes are those of the files (hashlib), the
versions those of the installed distributions (importlib.metadata), nothing optional is
imported, and a stamped result keeps its provenance through NetCDF.

Fast: nothing here samples.
"""

from __future__ import annotations

import hashlib
import importlib.metadata
import os
import platform
import subprocess
import sys
from datetime import datetime, timezone
from pathlib import Path

import numpy as np
import pytest
import xarray as xr

from bayesgran import __version__
from bayesgran._arviz import az
from bayesgran.inference.store import read_netcdf, write_netcdf
from bayesgran.provenance import PREFIX, provenance, read_provenance, source_sha256, stamp
from bayesgran.scene import load_scene

ROOT = Path(__file__).resolve().parents[1]
COKE_SCENE = ROOT / "tests" / "data" / "scenes" / "coke.toml"
ROCKFILL = ROOT / "models" / "rockfill_triaxial.toml"
MATRIX = ROOT / "models" / "breakage_matrix_ch4.toml"
REQUIRED = ("numpy", "scipy", "pymc", "pytensor", "arviz", "xarray", "netCDF4")
OPTIONAL = ("jax", "numpyro", "blackjax", "dask")


def sha256(path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def installed(name: str) -> bool:
    try:
        importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return False
    return True


def small_idata(draws: int = 5) -> az.InferenceData:
    rng = np.random.default_rng(0)
    return az.from_dict(posterior={"lambda_p": rng.random((2, draws))},
                        sample_stats={"diverging": np.zeros((2, draws), dtype=bool)},
                        observed_data={"passing": np.linspace(0.1, 1.0, 4)})


def test_scene_file_text_and_hash():
    prov = provenance(load_scene(COKE_SCENE), started=datetime.now(timezone.utc))
    assert prov["scene_file"] == str(COKE_SCENE)
    assert prov["scene_sha256"] == sha256(COKE_SCENE)
    assert prov["scene_toml"] == COKE_SCENE.read_text(encoding="utf-8")


@pytest.mark.parametrize("scene_file, roles", [
    (COKE_SCENE, {"data": "tests/data/coke_compression.csv"}),
    (MATRIX, {"data": "data/breakage_matrix_ch4.csv", "mixtures": "data/mixtures_ch4.csv"}),
    (ROCKFILL, {"data": "data/changhe_rockfill_triaxial.csv",
                "isotropic": "data/changhe_rockfill_isotropic.csv",
                "truth": "data/triaxial_truth.csv"}),
], ids=["psd", "breakage_matrix", "triaxial"])
def test_every_data_file_of_the_scene_is_hashed(scene_file, roles):
    prov = provenance(load_scene(scene_file))
    recorded = {k.removeprefix("data_file_") for k in prov if k.startswith("data_file_")}
    assert recorded == set(roles)
    for role, relative in roles.items():
        assert prov[f"data_file_{role}"] == str(ROOT / relative)
        assert prov[f"data_sha256_{role}"] == sha256(ROOT / relative)


def test_extra_data_files_and_seeds(tmp_path):
    extra = tmp_path / "truth.csv"
    extra.write_bytes(b"lambda_p,kappa_p\n0.47,0.68\n")
    prov = provenance(load_scene(COKE_SCENE), seeds={"study": 11}, data_files={"truth": extra})
    assert prov["data_sha256_truth"] == sha256(extra)
    assert prov["data_sha256_data"] == sha256(ROOT / "tests/data/coke_compression.csv")
    assert prov["seed_sampler"] == load_scene(COKE_SCENE).sampler.random_seed == 2020
    assert prov["seed_study"] == 11


def test_without_a_scene_only_what_is_given():
    prov = provenance(seeds={"study": 3}, argv=["study", "--n", "2"])
    assert prov["seed_study"] == 3 and prov["command"] == "study --n 2"
    assert not any(k.startswith(("scene_", "data_")) for k in prov)


def test_versions_are_those_of_the_installed_distributions():
    prov = provenance(load_scene(COKE_SCENE))
    assert prov["version_bayesgran"] == __version__
    assert prov["version_python"] == platform.python_version()
    for name in REQUIRED:
        assert prov[f"version_{name}"] == importlib.metadata.version(name), name
    for name in OPTIONAL:
        if installed(name):
            assert prov[f"version_{name}"] == importlib.metadata.version(name), name
        else:
            assert f"version_{name}" not in prov, name


def test_the_source_hash_is_of_every_python_file_path_and_content(tmp_path):
    def tree(files):
        root = tmp_path / str(len(list(tmp_path.iterdir())))
        for name, text in files.items():
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_text(text)
        return source_sha256(root)

    base = {"a.py": "x = 1\n", "sub/b.py": "y = 2\n"}
    expected = hashlib.sha256(b"a.py\0x = 1\n\0sub/b.py\0y = 2\n\0").hexdigest()
    assert tree(base) == expected
    assert tree({**base, "notes.txt": "not source"}) == expected     # only *.py
    assert tree({**base, "a.py": "x = 2\n"}) != expected            # one byte changed
    assert tree({"c.py": "x = 1\n", "sub/b.py": "y = 2\n"}) != expected  # renamed
    package = Path(__import__("bayesgran").__file__).parent
    assert provenance()["source_sha256_bayesgran"] == source_sha256(package)


def test_optional_packages_not_installed_are_left_out(monkeypatch):
    real = importlib.metadata.version

    def without_dask(name):
        if name == "dask":
            raise importlib.metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(importlib.metadata, "version", without_dask)
    prov = provenance()
    assert "version_dask" not in prov and prov["version_pymc"] == real("pymc")


def test_run_facts():
    started = datetime(2025, 5, 1, 12, 0, 7, tzinfo=timezone.utc)
    prov = provenance(argv=["bayesgran", "run", "my scene.toml"], started=started)
    assert prov["started_utc"] == "2025-05-01T12:00:07Z"
    assert prov["command"] == "bayesgran run 'my scene.toml'"
    assert prov["working_dir"] == os.getcwd()
    assert prov["cpu_count"] == os.cpu_count()
    assert prov["platform"] == platform.platform()
    assert all(isinstance(v, (str, int)) and not isinstance(v, bool) for v in prov.values())


def test_provenance_of_a_psd_scene_imports_neither_jax_nor_dask():
    code = (
        "import sys\n"
        "from bayesgran.provenance import provenance\n"
        "from bayesgran.scene import load_scene\n"
        f"prov = provenance(load_scene({str(COKE_SCENE)!r}))\n"
        "loaded = sorted({m.split('.')[0] for m in sys.modules} & "
        "{'jax', 'jaxlib', 'numpyro', 'blackjax', 'dask', 'distributed'})\n"
        "print(loaded, 'version_jax' in prov)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, check=True)
    assert proc.stdout.split("\n")[0] == f"[] {installed('jax')}"


def test_stamped_result_round_trips_through_netcdf(tmp_path):
    prov = provenance(load_scene(COKE_SCENE), seeds={"extra": 5})
    ended = datetime(2025, 5, 1, 13, 0, 0, tzinfo=timezone.utc)
    idata = stamp(small_idata(), prov, ended=ended)
    path = write_netcdf(idata, tmp_path / "posterior.nc")
    back = read_netcdf(path)
    assert read_provenance(back) == {**prov, "ended_utc": "2025-05-01T13:00:00Z"}
    for group in back.groups():
        attrs = back[group].attrs
        assert int(attrs["complete"]) == 1 and "interrupted" not in attrs, group
        assert attrs[f"{PREFIX}scene_sha256"] == sha256(COKE_SCENE), group
        assert attrs[f"{PREFIX}data_sha256_data"] == prov["data_sha256_data"], group
        assert attrs[f"{PREFIX}seed_sampler"] == 2020, group
        assert attrs[f"{PREFIX}version_bayesgran"] == __version__, group
        assert attrs[f"{PREFIX}source_sha256_bayesgran"] == source_sha256(), group
    assert f"{PREFIX}scene_toml" not in back.observed_data.attrs  # short form only


def test_each_group_read_alone_says_where_it_came_from(tmp_path):
    prov = provenance(load_scene(COKE_SCENE))
    path = write_netcdf(stamp(small_idata(), prov), tmp_path / "posterior.nc")
    alone = xr.open_dataset(path, group="observed_data", engine="netcdf4")
    try:
        short = read_provenance(alone)
    finally:
        alone.close()
    assert short["scene_file"] == str(COKE_SCENE)
    assert short["scene_sha256"] == prov["scene_sha256"]
    assert short["started_utc"] == prov["started_utc"] and "ended_utc" in short


def test_partial_result_is_marked_on_every_group(tmp_path):
    prov = provenance(load_scene(COKE_SCENE))
    when = "2025-05-01T12:00:00Z by SIGINT"
    back = read_netcdf(write_netcdf(stamp(small_idata(), prov, interrupted=when),
                                    tmp_path / "posterior.partial.nc"))
    for group in back.groups():
        assert int(back[group].attrs["complete"]) == 0, group
        assert back[group].attrs["interrupted"] == when, group


def test_stamp_on_a_dataset(tmp_path):
    """Recovery studies stamp a plain Dataset."""
    prov = provenance(seeds={"study": 1})
    ds = stamp(xr.Dataset({"coverage": ("parameter", [0.9, 0.85])}), prov)
    ds.to_netcdf(tmp_path / "study.nc", engine="netcdf4")
    with xr.open_dataset(tmp_path / "study.nc", engine="netcdf4") as back:
        assert read_provenance(back) == read_provenance(ds)
        assert int(back.attrs["complete"]) == 1
    assert read_provenance(ds)["seed_study"] == 1


def test_result_without_provenance():
    assert read_provenance(small_idata()) == {}
