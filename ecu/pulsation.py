"""Pulsation filter of the position measurement, eq. (13).

To keep the position controller from acting on the exhaust pulsations, the
measured position is low-pass filtered below the exhaust-valve opening
frequency, with the cut-off of eq. (13):

    f_cutoff = n_v * (N_e - dN_margin) / 60   [Hz]

``n_v`` exhaust-valve openings per engine revolution (2 for an inline four),
``N_e`` the engine speed from ENG_Status, ``dN_margin`` a margin in rpm.

Filter design (scipy.signal): a 2nd-order elliptic (Cauer) low-pass, one
biquad, 1 dB pass-band ripple, 20 dB stop band, scaled to unity gain at DC
(an even-order elliptic sits rp below it, and a position must not be
scaled).  The requirement is attenuation at the pulsation frequency
f_p = n_v N_e / 60; the cost is phase lag inside the position loop
(crossover ~5 Hz).  The elliptic's transmission zero just above its pass
band buys the attenuation with a cut-off closer to f_p, so with less lag
than a Butterworth: with ``dN_margin`` = 1500 rpm, at 2400 rpm (30 Hz)
-27 dB with 4.7 ms against the Butterworth's -17 dB with 7.5 ms, at 3000
rpm (50 Hz) -16 dB with 2.8 ms against -13 dB with 4.5 ms; a 4th order
would cost two biquads and more lag for the same attenuation.  Below its
cut-off the filter's phase is that of a pure delay to within a few percent
across the loop bandwidth (4.73 ms at DC, 4.80 ms at 5 Hz for 30 Hz).

Phase lag in the observer: the filtered position is z_f[k] ~ x2[k - d],
d = round(tau / Ts), with ``tau`` the DC group delay of the design in use
(:attr:`PulsationFilter.tau_s`).  The controller runs its observer in that
lagged time and predicts the state over the d samples with the commands
already sent (a Smith predictor, :mod:`ecu.electric`); the LQR design is
unchanged.  ``f_min_hz`` = 30 Hz bounds that lag to 4.7 ms: at 20 Hz (7 ms)
small steps overshot by 15-25 %, the filter being no longer close enough to
a delay there.  Where eq. (13) asks for less (below 2400 rpm) the exhaust
pulsation is weaker (lower load) and still attenuated: -9 dB at 1500 rpm,
-14 dB at 1800 rpm, little at idle.

Retuning as the engine speed changes: the coefficients are designed once,
on a grid of ``f_step_hz`` between ``f_min_hz`` and ``f_max_hz``, with
their DC group delays; the 1 kHz tick only indexes the table (scipy's
``sosfilt`` costs ~10 us a call, the biquad written out ~0.3 us).  The
table of the default parameters is stored (``ecu/pulsation_table.json``,
written by ``python tools/gen_pulsation_table.py``), so a process that runs
the default filter does not import scipy.signal (0.7 s); any other
parameter set is designed with scipy when the filter is made.  On a
retune the filter state is re-seated with ``sosfilt_zi`` scaled to the
last output, which is bumpless for a signal at rest.

Fallback: no engine-speed frame for ``stale_s`` (or none yet) - the engine
may run at any speed, so the filter stays in, at its lowest cut-off
``f_fallback_hz``, which attenuates the pulsation of any speed from about
1500 rpm up (9 dB and more) at the largest lag the loop tolerates.  A stopped engine has no
pulsation: bypass.  ENGINE_SPEED_LOST is the diagnostics' business.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, fields

import numpy as np

from dbc.errors import ConfigError


@dataclass(frozen=True)
class PulsationParams:
    """Design of the eq. (13) filter (frequencies in Hz, speeds in rpm, times in s)."""

    n_v: int = 2  # exhaust-valve openings per revolution: inline four
    dN_margin: float = 1500.0  # rpm
    f_min_hz: float = 30.0
    f_max_hz: float = 200.0
    f_step_hz: float = 1.0  # table grid of the precomputed designs
    f_fallback_hz: float = 30.0  # engine speed missing or stale
    stale_s: float = 0.1  # ten ENG_Status periods
    running_rpm: float = 300.0  # below this the engine is stopped: no pulsation
    kind: str = "ellip"  # "ellip" (Cauer) or "butter"
    order: int = 2
    rp_db: float = 1.0  # elliptic: pass-band ripple
    rs_db: float = 20.0  # elliptic: stop-band attenuation
    Ts: float = 0.001  # sample time of the position measurement

    def __post_init__(self) -> None:
        if self.n_v < 1 or self.dN_margin < 0.0 or self.order not in (1, 2, 3, 4):
            raise ConfigError("pulsation filter: need n_v >= 1, dN_margin >= 0, order 1 to 4")
        if self.kind not in ("ellip", "butter") or not 0.0 < self.rp_db < self.rs_db:
            raise ConfigError("pulsation filter: kind 'ellip' or 'butter', 0 < rp_db < rs_db")
        nyquist = 0.5 / self.Ts if self.Ts > 0 else 0.0
        if not 0.0 < self.f_min_hz <= self.f_max_hz < 0.9 * nyquist:
            raise ConfigError("pulsation filter: need 0 < f_min_hz <= f_max_hz < 0.9 * Nyquist")
        if not self.f_min_hz <= self.f_fallback_hz <= self.f_max_hz or self.f_step_hz <= 0.0:
            raise ConfigError("pulsation filter: f_fallback_hz must lie in [f_min_hz, f_max_hz], f_step_hz > 0")
        if self.stale_s <= 0.0:
            raise ConfigError("pulsation filter: stale_s must be > 0")


def f_cutoff(p: PulsationParams, speed_rpm: float) -> float:
    """Eq. (13): n_v (N_e - dN_margin) / 60, limited to the table range, Hz."""
    f = p.n_v * (speed_rpm - p.dN_margin) / 60.0
    return min(max(f, p.f_min_hz), p.f_max_hz)


@dataclass(frozen=True)
class _Design:
    f_hz: float
    sections: tuple[tuple[float, float, float, float, float], ...]  # (b0, b1, b2, a1, a2), a0 = 1
    zi: tuple[tuple[float, float], ...]  # sosfilt_zi: state at rest for a unit input
    tau_s: float  # group delay at DC


def _design(p: PulsationParams, f_hz: float) -> _Design:
    # imported here: scipy.signal costs most of a second to import, and only the design needs it
    from scipy import signal

    fs = 1.0 / p.Ts
    if p.kind == "ellip":
        sos = signal.ellip(p.order, p.rp_db, p.rs_db, f_hz, fs=fs, output="sos")
    else:
        sos = signal.butter(p.order, f_hz, fs=fs, output="sos")
    # unity gain at DC (an even-order elliptic sits rp_db below it): a position must not be scaled
    dc = float(np.prod([(s[0] + s[1] + s[2]) / (s[3] + s[4] + s[5]) for s in sos]))
    sos[0, :3] /= dc
    zi = signal.sosfilt_zi(sos)
    # group delay of the cascade at a frequency well inside the pass band
    tau = 0.0
    for sec in sos:
        _, gd = signal.group_delay((sec[:3], sec[3:]), w=[0.5], fs=1.0 / p.Ts)
        tau += float(gd[0]) * p.Ts
    sections = tuple((float(s[0]), float(s[1]), float(s[2]), float(s[4]), float(s[5])) for s in sos)
    return _Design(f_hz, sections, tuple((float(a), float(b)) for a, b in zi), tau)


def params_key(p: PulsationParams) -> tuple[tuple[str, float | int | str], ...]:
    """``p`` as (field, value) pairs: what a stored table is keyed on."""
    return tuple((f.name, getattr(p, f.name)) for f in fields(p))


def scipy_table(p: PulsationParams) -> tuple[_Design, ...]:
    """The designs on the cut-off grid of ``p``, designed with scipy.signal (~50 ms, and its import)."""
    n = math.floor((p.f_max_hz - p.f_min_hz) / p.f_step_hz + 1e-9) + 1
    return tuple(_design(p, p.f_min_hz + i * p.f_step_hz) for i in range(n))


TABLE_FILE = "pulsation_table.json"  # in this package: the default parameters' designs


def stored_table(p: PulsationParams) -> tuple[_Design, ...] | None:
    """The designs of ``p`` from ``ecu/pulsation_table.json`` when it holds that parameter set, else None."""
    import importlib.resources
    import json

    stored = json.loads(importlib.resources.files("ecu").joinpath(TABLE_FILE).read_text())
    if params_key(p) != tuple((str(name), value) for name, value in stored["params"]):
        return None
    return tuple(
        _Design(
            float(f),
            tuple((float(b0), float(b1), float(b2), float(a1), float(a2)) for b0, b1, b2, a1, a2 in sections),
            tuple((float(z1), float(z2)) for z1, z2 in zi),
            float(tau),
        )
        for f, sections, zi, tau in stored["designs"]
    )


@functools.lru_cache(maxsize=8)
def design_table(p: PulsationParams) -> tuple[_Design, ...]:
    """The designs on the cut-off grid of ``p``: the stored ones for the default parameters (scipy's,
    checked by ``tests/test_pulsation_table.py``), else :func:`scipy_table`; once per parameter set."""
    return stored_table(p) or scipy_table(p)


class PulsationFilter:
    """The eq. (13) low-pass, retuned from the engine speed; one :meth:`step` per sample."""

    def __init__(self, params: PulsationParams | None = None) -> None:
        self.p = p = params or PulsationParams()
        self._table = design_table(p)
        self._index = -1  # -1: bypassed
        self._state = [[0.0, 0.0] for _ in range(len(self._table[0].sections))]
        self.y = 0.0
        self.primed = False

    # --- tuning --------------------------------------------------------------
    def _table_index(self, f_hz: float) -> int:
        p = self.p
        i = round((f_hz - p.f_min_hz) / p.f_step_hz)
        return min(max(i, 0), len(self._table) - 1)

    def tune(self, f_hz: float | None) -> None:
        """Set the cut-off (``None``: bypass).  Cheap when the table entry does not change."""
        i = -1 if f_hz is None else self._table_index(f_hz)
        if i == self._index:
            return
        self._index = i
        if i >= 0 and self.primed:
            # re-seat the state for the new coefficients at the last output: bumpless at rest
            for st, (z1, z2) in zip(self._state, self._table[i].zi, strict=True):
                st[0], st[1] = z1 * self.y, z2 * self.y
        else:
            self.primed = False

    def tune_from_engine(self, speed_rpm: float | None, age_s: float | None) -> None:
        """Cut-off from the engine speed (eq. 13), or the fallback when it is missing or stale."""
        p = self.p
        if speed_rpm is None or age_s is None or age_s > p.stale_s:
            self.tune(p.f_fallback_hz)
        elif speed_rpm < p.running_rpm:
            self.tune(None)
        else:
            self.tune(f_cutoff(p, speed_rpm))

    @property
    def active(self) -> bool:
        """Whether the low-pass is in the measurement path."""
        return self._index >= 0

    @property
    def cutoff_hz(self) -> float | None:
        """The cut-off in use, Hz (``None``: bypassed)."""
        return self._table[self._index].f_hz if self._index >= 0 else None

    @property
    def tau_s(self) -> float:
        """Group delay at DC of the filter in use, s (0 when bypassed): the lag the observer compensates."""
        return self._table[self._index].tau_s if self._index >= 0 else 0.0

    def coefficients(self) -> list[tuple[float, float, float, float, float]]:
        """Sections (b0, b1, b2, a1, a2) in use; empty when bypassed (for tests against scipy)."""
        return list(self._table[self._index].sections) if self._index >= 0 else []

    # --- one sample -------------------------------------------------------------
    def step(self, x: float) -> float:
        """Filter one sample (direct form II transposed, as scipy.signal.sosfilt)."""
        if self._index < 0:
            self.y = x
            return x
        design = self._table[self._index]
        if not self.primed:
            # start at rest on the first sample, not from zero
            for st, (z1, z2) in zip(self._state, design.zi, strict=True):
                st[0], st[1] = z1 * x, z2 * x
            self.primed = True
        if len(design.sections) == 1:  # the default order: one biquad, written out (1 kHz path)
            st = self._state[0]
            b0, b1, b2, a1, a2 = design.sections[0]
            y = b0 * x + st[0]
            st[0] = b1 * x - a1 * y + st[1]
            st[1] = b2 * x - a2 * y
            self.y = y
            return y
        y = x
        for st, (b0, b1, b2, a1, a2) in zip(self._state, design.sections, strict=True):
            out = b0 * y + st[0]
            st[0] = b1 * y - a1 * out + st[1]
            st[1] = b2 * y - a2 * out
            y = out
        self.y = y
        return y

    def reset(self) -> None:
        """Forget the filter state (the next sample starts it at rest)."""
        self.primed = False
