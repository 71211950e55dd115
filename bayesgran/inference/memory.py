"""The memory a run will need, estimated before it starts, against what the machine has.

A posterior is held in memory while it is sampled and saved: every draw of every chain
stores the free parameters (as sampled and as reported), the deterministics, one
pointwise log-likelihood term per observed value and the sampler's statistics, as
float64. The estimate is

    bytes = BASELINE_BYTES + PEAK_COPIES * 8 * chains * draws * values_per_draw
            + 8 * PREDICTIVE_DRAWS * observed values

(``PREDICTIVE_DRAWS``: :data:`bayesgran.inference.calibrate.PREDICTIVE_DRAWS`, the
thinned draws of the predictive groups)

summed over the models a run fits (a ``[compare]`` run keeps every fit until the
comparison is made). ``PEAK_COPIES`` counts the copies a draw has at the peak: the
sampler's trace, the InferenceData built from it and the arrays written to NetCDF.
It is an upper estimate of order of magnitude, meant to stop a run that cannot fit
(``draws = 1000000000`` reached 8 GB within 77 s before it was killed), not to budget
one that can.
"""

from __future__ import annotations

import os

import numpy as np

from ..errors import SceneError

__all__ = ["BASELINE_BYTES", "PEAK_COPIES", "available_bytes", "check_memory",
           "run_bytes", "size_text", "values_per_draw"]

BASELINE_BYTES = 1 << 30
"""The process itself (Python, PyMC, PyTensor and JAX with their compiled functions)."""
PEAK_COPIES = 3
"""Copies of each draw held at once at the peak (trace, InferenceData, NetCDF arrays)."""
SAMPLE_STATS = 16
"""Sampler statistics per draw (NUTS: step size, tree depth, energy, divergences, ...)."""


def _sizes(model, variables) -> list[int]:
    """Number of values of each variable, from its shape at the model's initial point."""
    import pytensor
    from pytensor.compile.mode import Mode

    if not variables:
        return []
    shapes = pytensor.function(model.value_vars, [v.shape for v in variables],
                               on_unused_input="ignore",
                               mode=Mode(linker="py", optimizer="fast_compile"))
    point = model.initial_point()
    return [int(np.prod(s)) for s in shapes(**{v.name: point[v.name]
                                              for v in model.value_vars})]


def values_per_draw(model) -> tuple[int, int]:
    """``(values stored per draw, observed values)`` of a PyMC model: free variables as
    sampled and as reported, deterministics, one log-likelihood term per observed value
    and :data:`SAMPLE_STATS`."""
    stored = [*model.free_RVs, *model.value_vars, *model.deterministics]
    sizes = _sizes(model, stored + list(model.observed_RVs))
    observed = sum(sizes[len(stored):])
    return sum(sizes) + SAMPLE_STATS, observed


def _bytes(counts, chains: int, draws: int) -> int:
    """The estimate (module docstring) from each model's :func:`values_per_draw`."""
    from .calibrate import PREDICTIVE_DRAWS

    return BASELINE_BYTES + sum(
        8 * (PEAK_COPIES * chains * draws * per_draw + PREDICTIVE_DRAWS * observed)
        for per_draw, observed in counts)


def run_bytes(models, chains: int, draws: int) -> int:
    """Estimated peak memory of a run fitting ``models`` (module docstring), bytes."""
    return _bytes([values_per_draw(m) for m in models], chains, draws)


def available_bytes() -> int | None:
    """Memory available to a new process (Linux ``MemAvailable``; elsewhere the free
    physical pages), bytes; None where neither is known."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def size_text(n: float) -> str:
    """Bytes as ``"3.1 GiB"`` (MiB below 1 GiB, TiB from 1024 GiB)."""
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30)):
        if n >= scale:
            return f"{n / scale:.3g} {unit}"
    return f"{n / 2**20:.3g} MiB"


def check_memory(models, sampler, source=None, force: bool = False) -> int:
    """The run's estimated peak memory (bytes); a SceneError on ``sampler.draws`` if it
    exceeds the memory available, unless ``force``."""
    counts = [values_per_draw(m) for m in models]
    need, have = _bytes(counts, sampler.chains, sampler.draws), available_bytes()
    if have is not None and need > have and not force:
        per_draw = sum(c[0] for c in counts)
        raise SceneError(
            f"this run needs about {size_text(need)} of memory ({sampler.chains} chains x "
            f"{sampler.draws} draws x {per_draw} values x 8 bytes x {PEAK_COPIES} copies, "
            f"bayesgran.inference.memory) and {size_text(have)} is available; lower draws or "
            "chains, or pass --force to run anyway", source, "sampler.draws")
    return need
