"""Stopping a run cleanly on Ctrl-C (SIGINT) or SIGTERM.

PyMC 5's ``pm.sample`` catches ``KeyboardInterrupt`` itself: it ends the chain being
sampled and *returns* the draws made so far as if the run had finished (sequential
sampling even goes on with the next chain; with no chain past tuning it raises
``ValueError: Not enough samples to build a trace``). The return value alone cannot
tell an interrupted run from a complete one. Inside :func:`interruptible`, SIGINT and
SIGTERM raise ``KeyboardInterrupt`` (as Python's default SIGINT handler does) and
are remembered: :func:`interrupted` says whether, how and when, and
:func:`stop_sampling`, a ``pm.sample`` callback, ends every later chain at its first
draw.
"""

from __future__ import annotations

import contextlib
import signal
from dataclasses import dataclass

from .provenance import utc_iso

__all__ = ["Interruption", "interruptible", "interrupted", "stop_sampling"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


@dataclass(frozen=True)
class Interruption:
    """A signal that stopped the run.

    Attributes
    ----------
    signal : str
        ``"SIGINT"`` (Ctrl-C) or ``"SIGTERM"``.
    at_utc : str
        When it arrived, ISO 8601 UTC.
    exit_code : int
        128 + the signal number (130 for SIGINT, 143 for SIGTERM), as a shell reports.
    """

    signal: str
    at_utc: str
    exit_code: int

    def __str__(self) -> str:
        return f"{self.at_utc} by {self.signal}"


_received: list[Interruption] = []


def _interrupt(signum, frame):
    if not _received:
        _received.append(Interruption(signal.Signals(signum).name, utc_iso(), 128 + signum))
    raise KeyboardInterrupt(signal.Signals(signum).name)


@contextlib.contextmanager
def interruptible():
    """Within the block, SIGINT and SIGTERM raise ``KeyboardInterrupt`` and are
    remembered (:func:`interrupted`); the previous handlers are restored after it.

    Call from the main thread (Python delivers signals there).
    """
    previous = {sig: signal.signal(sig, _interrupt) for sig in _SIGNALS}
    _received.clear()
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        _received.clear()


def interrupted() -> Interruption | None:
    """The first SIGINT or SIGTERM received inside :func:`interruptible`, else None."""
    return _received[0] if _received else None


def stop_sampling(trace, draw) -> None:
    """``pm.sample`` callback: raise ``KeyboardInterrupt`` once the run is interrupted,
    so that sequential sampling does not go on with the next chain."""
    if _received:
        raise KeyboardInterrupt(_received[0].signal)
