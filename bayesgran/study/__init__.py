"""Recovery studies and simulation-based calibration (SBC) of a scene, at scale.

``bayesgran recover models/x.toml --replicates N`` draws N truths from the scene's
prior (or holds some fixed), simulates data from the scene's own likelihood,
calibrates every replicate with the scene's sampler settings on Dask workers, and
summarises coverage, SBC ranks, contraction, bias and diagnostics in ``study.nc``.

Modules: :mod:`~bayesgran.study.adapters` (what a scene kind provides; the protocol
and the PSD adapter), :mod:`~bayesgran.study.replicate` (one replicate and its file),
:mod:`~bayesgran.study.runner` (the study folder, Dask, resuming),
:mod:`~bayesgran.study.summary` (``study.nc``), :mod:`~bayesgran.study.sbc`
(the statistics on arrays), and one adapter module per scene kind besides the PSD one:
:mod:`~bayesgran.study.strength` (Weibull), :mod:`~bayesgran.study.matrix`,
:mod:`~bayesgran.study.markov`, :mod:`~bayesgran.study.triaxial` and
:mod:`~bayesgran.study.joint`. Dask is imported only when replicates run.
"""

from .adapters import PsdAdapter, RecoveryAdapter, draw_truth, make_adapter
from .replicate import StudyConfig, input_digests, run_replicate
from .runner import StudyMismatchError, run_study
from .summary import summarise

__all__ = ["PsdAdapter", "RecoveryAdapter", "StudyConfig", "StudyMismatchError",
           "draw_truth", "input_digests", "make_adapter", "run_replicate", "run_study",
           "summarise"]
