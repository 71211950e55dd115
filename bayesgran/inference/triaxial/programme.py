"""The test programme packed for the simulator: :class:`Programme`, :func:`programme`.

Part of :mod:`bayesgran.inference.triaxial` (see its docstring for the model)."""

from __future__ import annotations

from dataclasses import dataclass, field
from collections.abc import Sequence

import numpy as np

from ...errors import DataError


@dataclass(frozen=True, eq=False)
class Programme:
    """A test programme as padded arrays (tests x points); ``mask`` marks real points.

    p0 (kPa); e_init (void ratio at p = 0, NaN where the test gave e_shear) and
    e_shear (at the start of shear, NaN where it gave e_init); drained, axial_strain
    (final e1 of each test), e1 (recorded axial strains, padded with the last one),
    q (kPa), second (eps_v of drained tests, u in kPa of undrained ones); the
    isotropic tests: iso_e_init, iso_p (kPa), iso_e, iso_mask; the oedometer tests:
    oed_sigma_v (kPa) and oed_e of the loading branch (the first point, the anchor,
    included), oed_mask, and the unloading branch oed_unload_sigma_v, oed_unload_e,
    oed_unload_mask (kept for the report, not in the likelihood).
    """

    names: tuple[str, ...]
    p0: np.ndarray
    e_init: np.ndarray
    e_shear: np.ndarray
    drained: np.ndarray
    axial_strain: np.ndarray
    e1: np.ndarray
    mask: np.ndarray
    q: np.ndarray
    second: np.ndarray
    iso_names: tuple[str, ...] = ()
    iso_e_init: np.ndarray = field(default_factory=lambda: np.zeros(0))
    iso_p: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    iso_e: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    iso_mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    oed_names: tuple[str, ...] = ()
    oed_sigma_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    oed_e: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    oed_mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))
    oed_unload_sigma_v: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    oed_unload_e: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    oed_unload_mask: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), bool))

    @property
    def from_shear(self) -> np.ndarray:
        """True for the tests whose initial state is given by e_shear."""
        return np.isfinite(self.e_shear)

    @property
    def e_given(self) -> np.ndarray:
        """The void ratio each test gave: e_shear where given, else e_init (finite)."""
        return np.where(self.from_shear, self.e_shear, self.e_init)

    def iso_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The isotropic points flattened: p (kPa), observed e, and each point's e_init."""
        m = self.iso_mask
        return (self.iso_p[m], self.iso_e[m],
                np.broadcast_to(self.iso_e_init[:, None], m.shape)[m])

    def oed_points(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The oedometer loading points after each anchor, flattened: sigma_v (kPa),
        observed e, and each point's anchor sigma_v (kPa) and e."""
        m = self.oed_mask.copy()
        m[:, :1] = False
        anchor_sv = np.broadcast_to(self.oed_sigma_v[:, :1], m.shape)
        anchor_e = np.broadcast_to(self.oed_e[:, :1], m.shape)
        return self.oed_sigma_v[m], self.oed_e[m], anchor_sv[m], anchor_e[m]

    def steps(self, select: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Strain step to the previous point of its test and first-point flags of the
        points ``select`` (a tests x points mask), flattened in test order."""
        d_e1 = np.diff(self.e1, axis=1, prepend=self.e1[:, :1])
        first = np.zeros(self.e1.shape, bool)
        first[:, 0] = True
        return d_e1[select], first[select]


def _pad(rows: Sequence[np.ndarray], width: int, fill_last: bool) -> np.ndarray:
    out = np.zeros((len(rows), width))
    for i, r in enumerate(rows):
        out[i, :r.size] = r
        out[i, r.size:] = r[-1] if fill_last else 0.0
    return out


def _padded_block(rows: Sequence[np.ndarray]):
    """(values padded with the last one, zeros-padded values, mask) of ragged rows."""
    width = max((len(r) for r in rows), default=0)
    if not rows:
        return np.zeros((0, 0)), np.zeros((0, 0)), np.zeros((0, 0), bool)
    ones = [np.ones(len(r)) for r in rows]
    return (_pad(rows, width, True), _pad(rows, width, False),
            _pad(ones, width, False).astype(bool))


def _e_init(test, kind: str) -> float:
    e0 = test.metadata.get("e_init")
    if e0 is None:
        raise DataError(f"{kind} test '{test.name}' has no e_init (the void ratio before "
                        "isotropic compression, which places it on the ICL): add an "
                        "e_init column", test.path)
    return float(e0)


def _initial_state(test) -> tuple[float, float]:
    """(e_init, e_shear) of a triaxial test, NaN for the one it did not give."""
    e_init, e_shear = test.metadata.get("e_init"), test.metadata.get("e_shear")
    if (e_init is None) == (e_shear is None):
        has = "both" if e_init is not None else "neither"
        raise DataError(f"triaxial test '{test.name}' gives {has} of e_init (the void ratio "
                        "before isotropic compression, at p = 0) and e_shear (the void "
                        "ratio at the start of shear, after consolidation to p0): give "
                        "exactly one", test.path)
    return (np.nan, float(e_shear)) if e_init is None else (float(e_init), np.nan)


def _check_strain_steps(test) -> None:
    steps = np.diff(test.axial_strain)
    bad = np.nonzero(~(steps > 0))[0]
    if bad.size:
        e = float(test.axial_strain[bad[0] + 1])
        raise DataError(f"test '{test.name}': the axial strain does not increase at "
                        f"{e:.6g} ({100 * e:.6g} %, point {bad[0] + 2} of the test, "
                        f"{bad.size} such point(s)): the curves' residual model needs "
                        "strictly increasing strains; the reader's merge_repeated cleaning "
                        "option merges repeated readings", test.path, column="axial_strain")


def _oedometer_rows(test):
    """(sigma_v, e) of the loading and unloading branches of an oedometer test.

    The unloading void ratios continue the loading branch's strain-to-e map, which is
    affine in the axial strain (1D: d e = -(1 + e) d eps_v, eps_v = eps_a), fitted
    exactly through the first and last loading points of ``test.e``.
    """
    sv, eps, e = (np.asarray(a, dtype=float) for a in
                  (test.sigma_v_kPa, test.axial_strain, test.e))
    if sv.size < 2 or not np.all(np.diff(sv) > 0):
        raise DataError(f"oedometer test '{test.name}': the loading branch needs at least 2 "
                        "points of increasing sigma_v (the first one anchors the "
                        "compression line)", test.path, column="sigma_v_kPa")
    slope = (e[-1] - e[0]) / (eps[-1] - eps[0])
    sv_un = np.asarray(test.unloading_sigma_v_kPa, dtype=float)
    e_un = e[0] + slope * (np.asarray(test.unloading_axial_strain, dtype=float) - eps[0])
    return sv, e, sv_un, e_un


def programme(tests, isotropic=(), oedometer=()) -> Programme:
    """Pack :class:`~bayesgran.io.triaxial.TriaxialTest` s, isotropic and oedometer tests.

    A triaxial test gives ``metadata["e_init"]`` or ``metadata["e_shear"]`` (exactly
    one); its axial strains must increase strictly (the AR(1) residuals are degenerate
    on repeated strains). Oedometer tests (``OedometerTest``: ``sigma_v_kPa``,
    ``axial_strain``, ``e``, ``unloading_sigma_v_kPa``, ``unloading_axial_strain``)
    enter on their loading branch.
    """
    if not tests:
        raise DataError("no triaxial test to calibrate on")
    width = max(len(t) for t in tests)
    second = [t.eps_v if t.drained else t.u_kPa for t in tests]
    for t, s in zip(tests, second):
        _check_strain_steps(t)
        for label, v in (("q_kPa", t.q_kPa), ("eps_v" if t.drained else "u_kPa", s)):
            if not np.max(np.abs(v)) > 0:
                raise DataError(f"test '{t.name}': {label} is zero at every point (a "
                                "channel that was not recorded?)", t.path, column=label)
    states = np.array([_initial_state(t) for t in tests]).reshape(len(tests), 2)
    iso = list(isotropic)
    iso_p, _, iso_mask = _padded_block([t.p_kPa for t in iso])
    oed = [_oedometer_rows(t) for t in oedometer]
    oed_sv, _, oed_mask = _padded_block([r[0] for r in oed])
    un_width = max((r[2].size for r in oed), default=0)
    un_sv, un_e = np.zeros((len(oed), un_width)), np.zeros((len(oed), un_width))
    un_mask = np.zeros((len(oed), un_width), bool)
    for i, r in enumerate(oed):
        un_sv[i, :r[2].size], un_e[i, :r[2].size], un_mask[i, :r[2].size] = r[2], r[3], True
    return Programme(
        names=tuple(t.name for t in tests),
        p0=np.array([t.p0_kPa for t in tests]),
        e_init=states[:, 0], e_shear=states[:, 1],
        drained=np.array([t.drained for t in tests]),
        axial_strain=np.array([t.axial_strain[-1] for t in tests]),
        e1=_pad([t.axial_strain for t in tests], width, True),
        mask=_pad([np.ones(len(t)) for t in tests], width, False).astype(bool),
        q=_pad([t.q_kPa for t in tests], width, False),
        second=_pad(second, width, False),
        iso_names=tuple(t.name for t in iso),
        iso_e_init=np.array([_e_init(t, "isotropic") for t in iso]),
        iso_p=iso_p, iso_e=_padded_block([t.e for t in iso])[1], iso_mask=iso_mask,
        oed_names=tuple(t.name for t in oedometer),
        oed_sigma_v=oed_sv, oed_e=_padded_block([r[1] for r in oed])[1], oed_mask=oed_mask,
        oed_unload_sigma_v=un_sv, oed_unload_e=un_e, oed_unload_mask=un_mask,
    )
