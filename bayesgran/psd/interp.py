"""Reading a curve between its sizes: the one sieve interpolation.

A measured (or gridded) PSD is known at its sizes; between two of them the passing
fraction is linear in the caller's axis ``x`` (ln d by default in bayesgran, d for
``interp = "linear"``), and outside them it is unknown (NaN) unless the caller says
otherwise. :func:`interpolate` reads passing at sizes, :func:`interpolate_each` one
size per curve, :func:`crossing` the size where the curve reaches a passing fraction.
Values at the nodes are returned exactly (no round trip through the axis).
"""

from __future__ import annotations

import numpy as np

__all__ = ["crossing", "interpolate", "interpolate_each"]


def _blend(Fk, Fk1, w):
    return np.where(w == 0, Fk, np.where(w == 1, Fk1, Fk + w * (Fk1 - Fk)))


def interpolate(x_nodes: np.ndarray, F: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``F`` (..., n) given at the nodes ``x_nodes`` (1-D, increasing) at the points
    ``x`` (1-D): (..., m), linear in x, NaN outside [x_nodes[0], x_nodes[-1]]."""
    k = np.clip(np.searchsorted(x_nodes, x, side="right") - 1, 0, x_nodes.size - 2)
    w = (x - x_nodes[k]) / (x_nodes[k + 1] - x_nodes[k])
    out = _blend(F[..., k], F[..., k + 1], w)
    return np.where((x >= x_nodes[0]) & (x <= x_nodes[-1]), out, np.nan)


def interpolate_each(x_nodes: np.ndarray, F: np.ndarray, x) -> np.ndarray:
    """As :func:`interpolate` with one point per curve: ``x`` broadcasts against
    ``F.shape[:-1]``; returns that broadcast shape."""
    x = np.asarray(x, dtype=float)
    lead = np.broadcast_shapes(F.shape[:-1], x.shape)
    F = np.broadcast_to(F, lead + F.shape[-1:])
    x = np.broadcast_to(x, lead)
    k = np.clip(np.searchsorted(x_nodes, x, side="right") - 1, 0, x_nodes.size - 2)
    Fk = np.take_along_axis(F, k[..., None], axis=-1)[..., 0]
    Fk1 = np.take_along_axis(F, k[..., None] + 1, axis=-1)[..., 0]
    w = (x - x_nodes[k]) / (x_nodes[k + 1] - x_nodes[k])
    out = _blend(Fk, Fk1, w)
    return np.where((x >= x_nodes[0]) & (x <= x_nodes[-1]), out, np.nan)


def crossing(sizes: np.ndarray, F: np.ndarray, q, interp: str = "log",
             last: bool = False) -> np.ndarray:
    """The size (same unit as ``sizes``) where the curve ``F`` (..., n) crosses ``q``.

    ``last=False``: the smallest size where F reaches q (``F >= q``; the size of the
    node where F equals q, the smallest of a flat stretch); NaN where q lies outside
    the known part of the curve. ``last=True``: the largest size where F is still at
    most q (the interpolation towards the first node above q, from the node before
    it); NaN where F never exceeds q or already exceeds it at the first node.
    Interpolation linear in ln size (``interp="log"``) or in size (``"linear"``);
    ``q`` broadcasts against the leading axes of ``F``.
    """
    if interp not in ("log", "linear"):
        raise ValueError(f"interp must be 'log' or 'linear', got {interp!r}")
    x = np.log(sizes) if interp == "log" else np.asarray(sizes, dtype=float)
    q = np.asarray(q, dtype=float)
    lead = np.broadcast_shapes(F.shape[:-1], q.shape)
    F = np.broadcast_to(F, lead + F.shape[-1:])
    q = np.broadcast_to(q, lead)
    reached = F > q[..., None] if last else F >= q[..., None]
    has = reached.any(axis=-1)
    k = np.argmax(reached, axis=-1)
    km = np.maximum(k - 1, 0)
    Fk = np.take_along_axis(F, k[..., None], axis=-1)[..., 0]
    Fm = np.take_along_axis(F, km[..., None], axis=-1)[..., 0]
    exact = np.zeros_like(has) if last else has & (Fk == q)
    between = has & ~exact & (k > 0) & np.isfinite(Fm)
    w = np.where(between, q - np.where(between, Fm, 0.0), 0.0) / np.where(between, Fk - Fm,
                                                                          1.0)
    inside = x[km] + w * (x[k] - x[km])
    inside = np.exp(inside) if interp == "log" else inside
    return np.where(exact, np.asarray(sizes)[k], np.where(between, inside, np.nan))
