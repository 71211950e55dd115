"""The one sieve interpolation (bayesgran.psd.interp) against hand values."""

from __future__ import annotations

import numpy as np
import pytest

from bayesgran.psd.interp import crossing, interpolate, interpolate_each

SIZES = np.array([0.1, 1.0, 10.0, 100.0])          # mm, one decade apart
PASSING = np.array([0.0, 0.4, 0.4, 1.0])           # flat between 1 and 10 mm


def test_interpolate_is_linear_in_log_size_exact_at_nodes_and_nan_outside():
    x = np.log(np.array([0.1, np.sqrt(0.1), 1.0, 3.0, 100.0, 0.05, 200.0]))
    got = interpolate(np.log(SIZES), PASSING, x)
    assert got[0] == 0.0 and got[2] == 0.4 and got[4] == 1.0          # nodes, exactly
    assert got[1] == pytest.approx(0.2) and got[3] == 0.4             # half a decade; flat
    assert np.isnan(got[5]) and np.isnan(got[6])
    rows = np.stack([PASSING, PASSING ** 2])
    each = interpolate_each(np.log(SIZES), rows, np.log([np.sqrt(0.1), np.sqrt(1000.0)]))
    assert each == pytest.approx([0.2, (0.16 + 1.0) / 2])             # one point per row


@pytest.mark.parametrize("interp, expected", [("log", np.sqrt(0.1)), ("linear", 0.55)])
def test_crossing_inverts_the_interpolation(interp, expected):
    assert crossing(SIZES, PASSING, 0.2, interp) == pytest.approx(expected)
    assert crossing(SIZES, PASSING, 1.0, interp) == 100.0             # a node, exactly
    assert np.isnan(crossing(SIZES, PASSING + 0.1, 0.05, interp))     # below the data


def test_first_and_last_crossing_of_a_flat_stretch():
    assert crossing(SIZES, PASSING, 0.4) == 1.0                       # first size at 0.4
    assert crossing(SIZES, PASSING, 0.4, last=True) == pytest.approx(10.0)   # last at 0.4
    assert np.isnan(crossing(SIZES, PASSING, 1.0, last=True))         # never exceeds 1
    q = np.array([[0.1], [0.7]])                                       # broadcasts
    got = crossing(SIZES, np.stack([PASSING, PASSING]), q[:, 0])
    assert got == pytest.approx([10 ** (-1 + 0.25), 10 ** (1 + 0.5)])
