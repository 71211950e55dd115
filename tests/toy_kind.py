"""A toy scene kind for the registry tests: the mean ``mu`` (units of the readings) of
repeated readings with known scatter ``[toy] sd``, ``mu ~ Normal(0, 10)``.

The whole kind is this module; ``register_kind("toy", "toy_kind:ToyKind")`` adds it.
Its posterior is conjugate, so a recovery study of it is exact up to MCMC error.
"""

from __future__ import annotations

import numpy as np
import xarray as xr

from bayesgran.errors import SceneError
from bayesgran.kinds.base import PRIORS, SceneKind
from bayesgran.scene_checks import positive

PRIOR_SD = 10.0


class ToyKind(SceneKind):
    sections = {"toy": {"sd": float}, **PRIORS}

    def parse_spec(self, raw, path, psd_spec=None, evolution=None):
        return {"sd": float(positive(raw.get("toy", {}).get("sd", 1.0), path, "toy.sd"))}

    def load_data(self, scene):
        x = np.loadtxt(scene.data_path, delimiter=",", skiprows=1, ndmin=1)
        if x.size < 1:
            raise SceneError("no readings", scene.path, "data.path")
        return x

    def check_model(self, scene, data):
        return [_model(data, scene.kind_spec["sd"])]

    def calibrate(self, scene, data, sampler):
        return sampler.sample(_model(data, scene.kind_spec["sd"]))

    def report(self, idata, out_dir, title):
        from bayesgran.report.kinds import build_kind_report
        return build_kind_report(idata, out_dir, title, ["mu"], [])

    def recovery_adapter(self, scene, data):
        return ToyAdapter(len(data), scene.kind_spec["sd"], scene)


def _model(x, sd):
    import pymc as pm

    with pm.Model() as model:
        mu = pm.Normal("mu", 0.0, PRIOR_SD)
        pm.Normal("x", mu, sd, observed=x)
    return model


class ToyAdapter:
    parameters = ("mu",)
    units = {"mu": "1"}

    def __init__(self, n, sd, scene):
        self.n, self.sd, self.scene = n, sd, scene

    def draw_prior(self, rng, size):
        return {"mu": rng.normal(0.0, PRIOR_SD, size)}

    def simulate(self, truth, rng):
        return truth["mu"] + self.sd * rng.standard_normal(self.n)

    def calibrate(self, data, sampler):
        return ToyKind().calibrate(self.scene, data, sampler)

    def posterior_draws(self, idata):
        return {"mu": idata.posterior["mu"].values}

    def data_dataset(self, data):
        return xr.Dataset({"x": ("reading", data, {"units": "1"})})
