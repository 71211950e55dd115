"""Recovery studies of breakage-matrix scenes: replicate matrices of single-size tests.

The design of a replicate is the scene's: as many replicate matrices as it names, on
its size classes. At a truth (each breaking row's mean composition ``theta_row<k>``
and the concentration), the replicate rows are drawn from Dirichlet(c_k theta_k)
(:func:`bayesgran.inference.matrix.simulate_replicates`), the likelihood of
:func:`bayesgran.inference.matrix.build_breakage_matrix_model`. The scene's mixtures
are predictions, not data, and are left out.

Every entry of a row is one scalar of the study, ``theta_row<k>[<class>]`` (the last
entry of a row is fixed by the others: its rank is that of one minus their sum), and
``concentration`` (``concentration[<class>]`` per breaking row with
``concentration = "per_row"``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import xarray as xr

from ..errors import SimulationError
from ..inference.matrix import (DEFAULT_PRIORS, THETA_ALPHA, calibrate_breakage_matrix,
                                replicate_arrays, simulate_replicates)
from ..inference.priors import draw_prior

__all__ = ["BreakageMatrixAdapter"]


@dataclass(frozen=True)
class BreakageMatrixAdapter:
    """Recovery of a breakage-matrix scene (see the module docstring and
    :mod:`bayesgran.study.adapters` for the protocol)."""

    classes: tuple[str, ...]
    n_replicates: int
    concentration: str

    @classmethod
    def from_scene(cls, scene, data) -> "BreakageMatrixAdapter":
        """The adapter of a validated breakage-matrix scene and its (replicate
        matrices, mixtures)."""
        arr = replicate_arrays(data[0])
        return cls(arr.classes, len(arr.names), scene.kind_spec["concentration"])

    @property
    def _rows(self) -> range:
        return range(2, len(self.classes) + 1)

    @property
    def _concentrations(self) -> tuple[str, ...]:
        if self.concentration == "per_row":
            return tuple(f"concentration[{c}]" for c in self.classes[1:])
        return ("concentration",)

    @property
    def parameters(self) -> tuple[str, ...]:
        return (*self._concentrations,
                *(f"theta_row{k}[{c}]" for k in self._rows for c in self.classes[:k]))

    @property
    def units(self) -> dict[str, str]:
        return dict.fromkeys(self.parameters, "1")

    def draw_prior(self, rng, size):
        draws = {n: draw_prior(DEFAULT_PRIORS["concentration"], rng, size)
                 for n in self._concentrations}
        for k in self._rows:
            rows = rng.dirichlet(np.full(k, THETA_ALPHA), size)
            draws.update({f"theta_row{k}[{c}]": rows[:, j]
                          for j, c in enumerate(self.classes[:k])})
        return draws

    def simulate(self, truth, rng):
        """The scene's number of replicate matrices drawn at ``truth``."""
        n = len(self.classes)
        theta = np.zeros((n, n))
        theta[0, 0] = 1.0
        for k in self._rows:
            theta[k - 1, :k] = [truth[f"theta_row{k}[{c}]"] for c in self.classes[:k]]
        c = np.array([truth[name] for name in self._concentrations])
        matrices = simulate_replicates(theta, c if c.size > 1 else c[0], self.n_replicates,
                                       self.classes, rng)
        support = np.tril(np.ones((n, n), bool))
        for m in matrices:
            rows, cols = np.nonzero(support & (m.values <= 0))
            if rows.size:
                raise SimulationError(f"replicate '{m.name}' has entry ({rows[0] + 1}, "
                                      f"{cols[0] + 1}) = 0 (a Dirichlet draw below the "
                                      "smallest double); the likelihood needs every entry "
                                      "of a row's support > 0")
        return matrices

    def calibrate(self, data, sampler):
        return calibrate_breakage_matrix(data, None, sampler, concentration=self.concentration)

    def posterior_draws(self, idata):
        post = idata.posterior
        draws = ({"concentration": post["concentration"].values}
                 if self.concentration == "shared" else
                 {f"concentration[{c}]": post["concentration"].values[..., i]
                  for i, c in enumerate(self.classes[1:])})
        for k in self._rows:
            row = post[f"theta_row{k}"].values
            draws.update({f"theta_row{k}[{c}]": row[..., j]
                          for j, c in enumerate(self.classes[:k])})
        return draws

    def data_dataset(self, data) -> xr.Dataset:
        return xr.Dataset(
            {"T": (("replicate", "parent_class", "size_class"),
                   np.stack([m.values for m in data]),
                   {"long_name": "simulated replicate breakage matrix", "units": "1"})},
            coords={"replicate": [m.name for m in data], "parent_class": list(self.classes),
                    "size_class": list(self.classes)})
