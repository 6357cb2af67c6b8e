"""Which closed-loop modes an input shaper targets, and whether they are the ones that vibrate.

The residual vibration of a run is link j's tip deflection about its final value, w_j(t) -
w_j(t_final), over [t_ref_end, t_final] (the definition of
:attr:`flexctrl.performance.Metrics.residual_vibration_peak`). Its energy is split over the closed
loop's oscillatory modes (from :func:`flexctrl.robustness.closed_loop.closed_loop_modes` on the
design model, numbered 1.. in ascending natural frequency):

* the periodogram of every link's residual (rectangular window, zero-padded to 4x its length so
  the bands are sampled finely; a decaying transient has its energy at the window's start, which a
  tapering window would discard), summed over the links [m^2/Hz];
* mode k owns the band of frequencies nearer (in log frequency) to its damped frequency than to any
  other mode's, clipped to a factor :data:`BAND_FACTOR` either side of it (the truth plant's modes
  sit a little away from the design model's);
* its **share** is the band's energy over the residual's total energy (what lies outside every
  band - slow drift, modes the design model lacks - is the remainder).

``shaper_modes = "residual"`` targets the modes lighter than ``shaper_max_damping`` whose share is
at least :data:`MIN_SHARE` (at least the largest of them). A shaper is flagged when its targets
hold less than :data:`COVERED_SHARE` of the residual energy that lies in the modes' bands (the
remainder outside every band is nothing a shaper of these modes could target), when a light mode with a share of at
least :data:`MIN_SHARE` is left out, or when the shaped run's residual vibration peak is not at
least :data:`MIN_REDUCTION` below the unshaped run's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.signal

__all__ = ["ShaperModes", "ShaperReport", "mode_energy_shares", "residual_signal", "select_residual_modes",
           "shaper_flags", "BAND_FACTOR", "MIN_SHARE", "COVERED_SHARE", "MIN_REDUCTION"]

#: a mode's band extends at most this factor either side of its damped frequency
BAND_FACTOR = 1.5
#: share of the residual energy above which a light mode is a target ("residual") or must be one
MIN_SHARE = 0.10
#: share of the residual energy in the modes' bands that a shaper's targets must hold together
COVERED_SHARE = 0.5
#: the shaped run's residual vibration peak must be at least this fraction below the unshaped run's
MIN_REDUCTION = 0.10


def residual_signal(result, t_ref_end: float) -> tuple[np.ndarray, np.ndarray]:
    """(t [s], deviations [m] of shape (n_t, n_links)) of every tip deflection about its final value after t_ref_end."""
    names = [k for k in result.output_names if k.startswith("tip_deflection")]
    keep = result.t >= t_ref_end - 1e-12 if math.isfinite(t_ref_end) else np.zeros(result.t.shape, bool)
    w = np.column_stack([result.output(k) for k in names]) if names else np.zeros((result.t.size, 0))
    return result.t[keep], w[keep] - w[-1]


def mode_energy_shares(t, residual, damped_hz) -> tuple[np.ndarray, float]:
    """Share of the residual's energy in each mode's band (module docstring).

    Parameters
    ----------
    t : numpy.ndarray, shape (n_t,)
        Uniform sample times [s].
    residual : numpy.ndarray, shape (n_t,) or (n_t, n_signals)
        Deviations about the final value [m]; the signals' periodograms are summed.
    damped_hz : numpy.ndarray, shape (n_modes,)
        The modes' damped frequencies [Hz], ascending.

    Returns
    -------
    shares : numpy.ndarray, shape (n_modes,)
        Energy fraction of each band [-]; NaN when the residual has no energy or fewer than 8 samples.
    total : float
        The residual's mean square, summed over the signals: the integral of the periodogram
        [m^2] (Parseval; times the record's length it is the energy [m^2 s]).
    """
    t = np.asarray(t, float)
    x = np.asarray(residual, float).reshape(t.size, -1)
    f_m = np.asarray(damped_hz, float)
    nan = np.full(f_m.shape, math.nan)
    if t.size < 8 or not np.any(x):
        return nan, 0.0
    fs = 1.0 / float(np.mean(np.diff(t)))
    f, p = scipy.signal.periodogram(x, fs=fs, window="boxcar", nfft=4 * t.size, detrend=False, axis=0,
                                    scaling="density")
    p = p.sum(axis=1)
    df = f[1] - f[0]
    total = float(np.sum(p) * df)
    if not total > 0:
        return nan, 0.0
    logf = np.log(np.maximum(f_m, 1e-300))
    mids = np.exp(0.5 * (logf[1:] + logf[:-1]))
    lo = np.maximum(np.concatenate([[0.0], mids]), f_m / BAND_FACTOR)
    hi = np.minimum(np.concatenate([mids, [np.inf]]), f_m * BAND_FACTOR)
    shares = np.array([np.sum(p[(f >= a) & (f < b)]) * df / total for a, b in zip(lo, hi)])
    return shares, total


def select_residual_modes(shares, light) -> np.ndarray:
    """0-based indices of the light modes with a share >= MIN_SHARE (at least the largest light one).

    ``light``: boolean mask of the modes lighter than ``shaper_max_damping``. With no residual
    energy to go by (NaN shares) every light mode is a target.
    """
    shares = np.asarray(shares, float)
    light = np.asarray(light, bool)
    cand = np.flatnonzero(light)
    if cand.size == 0:
        return cand
    if not np.all(np.isfinite(shares[cand])):
        return cand
    pick = cand[shares[cand] >= MIN_SHARE]
    return pick if pick.size else cand[[int(np.argmax(shares[cand]))]]


@dataclass(frozen=True, kw_only=True)
class ShaperModes:
    """The closed loop's oscillatory modes as the shaper table shows them (1-based ``number``).

    ``omega`` [rad/s] natural frequency, ``zeta`` [-], ``damped_hz`` [Hz], ``share`` of the unshaped
    run's residual energy [-] (NaN: not measurable), ``light`` (zeta < shaper_max_damping),
    ``targeted`` by the shaper.
    """

    number: tuple
    omega: tuple
    zeta: tuple
    damped_hz: tuple
    share: tuple
    light: tuple
    targeted: tuple


@dataclass(frozen=True, kw_only=True)
class ShaperReport:
    """One shaped controller's shaper: targets, size, effect, flags.

    Attributes
    ----------
    kind : str
        Shaper kind (e.g. ``"zv"``).
    selection : str
        ``"residual"`` or ``"explicit"`` (how the targets were chosen).
    max_damping : float
        ``shaper_max_damping`` of the entry [-].
    modes : ShaperModes
        Every oscillatory closed-loop mode with its share and whether it is targeted.
    duration : float
        The shaper's length, the delay it adds [s].
    n_impulses : int
    times, amplitudes : tuple of float
        Impulse times [s] and amplitudes [-].
    unshaped_peak, unshaped_rms, shaped_peak, shaped_rms : float
        Residual vibration (worst link) of the unshaped and shaped runs [m].
    flags : tuple of str
        Why the shaper is suspect (empty: it is not).
    """

    kind: str
    selection: str
    max_damping: float
    modes: ShaperModes
    duration: float
    n_impulses: int
    times: tuple
    amplitudes: tuple
    unshaped_peak: float
    unshaped_rms: float
    shaped_peak: float
    shaped_rms: float
    flags: tuple = ()

    @property
    def targets(self) -> tuple:
        """1-based numbers of the targeted modes."""
        return tuple(n for n, t in zip(self.modes.number, self.modes.targeted) if t)


def shaper_flags(modes: ShaperModes, *, unshaped_peak: float, shaped_peak: float) -> tuple:
    """Reasons a shaper is suspect (module docstring); empty when its targets carry the residual and it helps."""
    out = []
    share = np.asarray(modes.share, float)
    tgt = np.asarray(modes.targeted, bool)
    light = np.asarray(modes.light, bool)
    if np.all(np.isfinite(share)) and share.size:
        in_bands = float(share.sum())
        covered = float(share[tgt].sum()) / in_bands if in_bands > 0 else 0.0
        if covered < COVERED_SHARE:
            out.append(f"its targets hold only {100 * covered:.0f} % of the unshaped run's residual vibration energy "
                       f"in the closed-loop modes' bands ({100 * in_bands:.0f} % of it lies in those bands)")
        missed = [int(n) for n, s, t, lt in zip(modes.number, share, tgt, light) if s >= MIN_SHARE and not t and lt]
        if missed:
            out.append(f"it leaves out mode(s) {missed}, which carry at least {100 * MIN_SHARE:g} % each of the "
                       "residual vibration energy")
    if math.isfinite(unshaped_peak) and math.isfinite(shaped_peak) and unshaped_peak > 0:
        if shaped_peak > (1.0 - MIN_REDUCTION) * unshaped_peak:
            out.append(f"it does not reduce the residual vibration peak by {100 * MIN_REDUCTION:g} % "
                       f"({1e3 * shaped_peak:.3g} mm shaped against {1e3 * unshaped_peak:.3g} mm unshaped)")
    return tuple(out)
