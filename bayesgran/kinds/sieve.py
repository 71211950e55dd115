"""Sieve curves as the PSD, Markov and joint kinds read them."""

from __future__ import annotations

from ..errors import SceneError

__all__ = ["Curves", "read_curves", "data_format"]


class Curves(list):
    """The sieve curves of a scene, with the reader's cleaning records (``cleaning``)."""

    def __init__(self, curves, cleaning=()):
        super().__init__(curves)
        self.cleaning = tuple(cleaning)


def data_format(scene, block: str) -> dict:
    """The reader keywords of ``[data.format.<block>]`` (empty without one)."""
    return (scene.formats or {}).get(block, {})


def read_curves(scene, path, samples=None) -> Curves:
    """The sieve curves of ``path`` read with ``[data.format.sieve]``; only ``samples``
    (``[data] samples``) when given."""
    from ..io import read_sieve_csv

    data = read_sieve_csv(path, **data_format(scene, "sieve"))
    if samples is None:
        return Curves(data.curves, data.cleaning)
    missing = [s for s in samples if s not in data.samples()]
    if missing:
        raise SceneError(f"samples {missing} are not in {path}; it has {data.samples()}",
                         scene.path, "data.samples")
    return Curves((data[s] for s in samples), data.cleaning)
