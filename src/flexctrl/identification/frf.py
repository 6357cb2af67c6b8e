"""Frequency response from a record (H1 estimator) and modal peaks fitted to it, with uncertainties.

H1 estimate: H(f) = G_uy(f) / G_uu(f) from Welch-averaged spectra (scipy.signal.csd / welch), with the
ordinary coherence gamma^2 = |G_uy|^2 / (G_uu G_yy) (scipy.signal.coherence). Its random error
(Bendat & Piersol, Random Data, 4th ed., eq. 9.90) is, for n_d independent averages,

    std(H) ~ |H| sqrt((1 - gamma^2) / (2 n_d gamma^2))   per real and imaginary part,

with n_d the number of segments reduced for the window's overlap (Welch's equivalent number of
averages for a Hann window at 50 % overlap is n_seg / 1.056, from the window's overlap correlation).

Modal peaks: in a band around each resonance the estimate is fitted, weighted by 1/std^2, with one
pole pair and a residual constant,

    H(s) ~ (a + b s) / (s^2 + 2 zeta omega s + omega^2) + c,    s = 2 pi i f,

(a, b, c complex: the sampling's delay and the other modes' tails tilt the phase) by nonlinear
least squares with its analytic Jacobian; the covariance of (omega, zeta) is (J^T W J)^-1. A Welch
estimate is not H itself but H smoothed by the window's power kernel |W(nu)|^2 (for a white input,
the expected G_uy at f is int |W(f - nu)|^2 H(nu) d nu times G_uu): near a lightly damped resonance this leakage
widens the peak and biases the damping up by a few percent at a resolution of a quarter of the
half-power bandwidth. The fit therefore matches the kernel-smoothed model sum_q c_q H(f + d_q) to
the estimate (the Hann kernel sampled at 1/8 bin over +-4 bins), which removes that bias. In
simulations (two modes, white input, tests/test_identification_records.py) the stated standard
deviations were conservative (normalised errors with an rms of about 0.7).

sdypy-EMA (LSCF/LSFD) was evaluated for the fit and not adopted: it gives no uncertainties, its
pole selection failed on a clean two-mode test FRF, and it installs pylint, pytest, pydantic, tqdm
and file-format readers as run-time dependencies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize
import scipy.signal

from ..errors import ParameterError, SolverError

__all__ = ["FrequencyResponse", "ModalPeaks", "frequency_response_estimate", "modal_peaks"]



def _hann_kernel(nperseg: int, fs: float, oversample: int = 8, reach: int = 4):
    """Offsets [Hz] and weights (sum 1) of the Hann window's power kernel |W(nu)|^2 over +-reach bins."""
    w = scipy.signal.get_window("hann", nperseg)
    W = np.fft.fft(w, oversample * nperseg)
    q = np.arange(-reach * oversample, reach * oversample + 1)
    c = np.abs(W[q % W.size]) ** 2
    return q * fs / (oversample * nperseg), c / c.sum()


@dataclass(frozen=True, kw_only=True, eq=False)
class FrequencyResponse:
    """An H1 frequency-response estimate.

    Attributes
    ----------
    frequency_hz : numpy.ndarray, shape (n_f,)
    response : numpy.ndarray of complex, shape (n_f, n_y)
        H1 = G_uy / G_uu [output unit per input unit].
    coherence : numpy.ndarray, shape (n_f, n_y)
    std : numpy.ndarray, shape (n_f, n_y)
        Standard deviation of the real and of the imaginary part of each H value.
    n_averages : float
        Equivalent number of independent averages.
    resolution_hz : float
        Frequency spacing (sampling rate / segment length).
    output_names : tuple of str
    kernel_offsets_hz, kernel_weights : numpy.ndarray
        The window's power kernel (offsets [Hz], weights summing to 1) that smooths H in the estimate.
    """

    frequency_hz: np.ndarray
    response: np.ndarray
    coherence: np.ndarray
    std: np.ndarray
    n_averages: float
    resolution_hz: float
    output_names: tuple[str, ...]
    kernel_offsets_hz: np.ndarray
    kernel_weights: np.ndarray


def _uniform_rate(t: np.ndarray) -> float:
    if t.ndim != 1 or t.size < 4:
        raise ParameterError(f"t must be a 1-D array of at least 4 sample times [s], got shape {t.shape}")
    dt = np.diff(t)
    if not np.all(np.isfinite(t)) or np.any(dt <= 0):
        raise ParameterError("t must be finite and strictly increasing [s]")
    if np.max(np.abs(dt - dt.mean())) > 1e-6 * dt.mean():
        raise ParameterError(f"t must be uniformly sampled; the steps vary from {dt.min():.6g} to {dt.max():.6g} s")
    return 1.0 / float(dt.mean())


def frequency_response_estimate(t, u, y, *, resolution_hz: float | None = None, nperseg: int | None = None,
                                output_names=None) -> FrequencyResponse:
    """H1 frequency response from input ``u`` to outputs ``y`` sampled at times ``t``.

    Parameters
    ----------
    t : array_like, shape (n,)
        Uniform sample times [s].
    u : array_like, shape (n,)
        Input (e.g. motor torque [N m]).
    y : array_like, shape (n,) or (n, n_y)
        Outputs (e.g. hub angle [rad]).
    resolution_hz : float, optional
        Frequency spacing wanted; sets the segment length fs / resolution. Default: 8 segments.
    nperseg : int, optional
        Segment length in samples (instead of ``resolution_hz``).
    output_names : sequence of str, optional

    Raises
    ------
    ParameterError
        Shapes, non-finite values, non-uniform times, or a record too short for the resolution (fewer
        than two segments).
    """
    t, u = np.asarray(t, float), np.asarray(u, float)
    y = np.asarray(y, float)
    y = y[:, None] if y.ndim == 1 else y
    fs = _uniform_rate(t)
    if u.shape != t.shape or y.shape[0] != t.size:
        raise ParameterError(f"u and y need {t.size} samples like t, got shapes {u.shape}, {y.shape}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(y))):
        raise ParameterError("u and y must be finite (no NaN or inf samples)")
    if resolution_hz is not None and nperseg is not None:
        raise ParameterError("give resolution_hz or nperseg, not both")
    if resolution_hz is not None:
        if not (isinstance(resolution_hz, (int, float)) and resolution_hz > 0):
            raise ParameterError(f"resolution_hz must be > 0 Hz, got {resolution_hz!r}")
        nperseg = int(round(fs / resolution_hz))
    elif nperseg is None:
        nperseg = t.size // 4
    n_seg = (t.size - nperseg // 2) // (nperseg // 2) if nperseg >= 2 else 0
    if nperseg < 8 or n_seg < 2:
        need = 1.5 * (fs / resolution_hz if resolution_hz else nperseg) / fs
        raise ParameterError(
            f"record too short for the requested resolution: {t.size} samples ({t.size / fs:.3g} s) give fewer "
            f"than two segments of {nperseg} samples; record at least {need:.3g} s or ask for a coarser resolution")
    kw = dict(fs=fs, window="hann", nperseg=nperseg, noverlap=nperseg // 2)
    f, Puu = scipy.signal.welch(u, **kw)
    H, coh = [], []
    for k in range(y.shape[1]):
        _, Puy = scipy.signal.csd(u, y[:, k], **kw)
        _, c = scipy.signal.coherence(u, y[:, k], **kw)
        H.append(Puy / Puu)
        coh.append(c)
    H, coh = np.column_stack(H), np.clip(np.column_stack(coh), 1e-12, 1.0)
    n_d = n_seg / 1.056
    std = np.abs(H) * np.sqrt((1.0 - coh) / (2.0 * n_d * coh))
    names = tuple(output_names) if output_names is not None else tuple(f"y{k + 1}" for k in range(y.shape[1]))
    offsets, weights = _hann_kernel(nperseg, fs)
    return FrequencyResponse(frequency_hz=f, response=H, coherence=coh, std=std, n_averages=n_d,
                             resolution_hz=fs / nperseg, output_names=names, kernel_offsets_hz=offsets,
                             kernel_weights=weights)


@dataclass(frozen=True, kw_only=True, eq=False)
class ModalPeaks:
    """Natural frequencies and damping ratios fitted to an FRF, one per band.

    Attributes
    ----------
    frequency_hz, frequency_std_hz : numpy.ndarray, shape (n,)
        Undamped natural frequency omega / 2 pi [Hz] and its standard deviation.
    damping_ratio, damping_std : numpy.ndarray, shape (n,)
    bands : numpy.ndarray, shape (n, 2)
        Frequency band [Hz] of each fit.
    chi_square : numpy.ndarray, shape (n,)
        Weighted residual sum of each band's fit (per degree of freedom ~1 when the model fits).
    """

    frequency_hz: np.ndarray
    frequency_std_hz: np.ndarray
    damping_ratio: np.ndarray
    damping_std: np.ndarray
    bands: np.ndarray
    chi_square: np.ndarray


def _auto_bands(frf: FrequencyResponse, k: int, n_peaks: int, f_min: float):
    mag = np.abs(frf.response[:, k])
    f = frf.frequency_hz
    ok = f > max(f_min, 2 * frf.resolution_hz)
    logm = np.where(ok, np.log(np.maximum(mag, 1e-300)), -np.inf)
    peaks, props = scipy.signal.find_peaks(np.where(ok, logm, logm[ok].min()), prominence=1.0)
    if peaks.size == 0:
        raise ParameterError("no resonance peak found in the FRF; give the bands explicitly")
    peaks = np.sort(peaks[np.argsort(-props["prominences"])[:n_peaks]])
    bands = []
    for p in peaks:
        half = mag[p] / math.sqrt(2)
        lo, hi = p, p
        while lo > 0 and mag[lo] > half:
            lo -= 1
        while hi < f.size - 1 and mag[hi] > half:
            hi += 1
        width = max((hi - lo) * frf.resolution_hz, 4 * frf.resolution_hz)
        bands.append((max(f[p] - 2.5 * width, f[1]), f[p] + 2.5 * width))
    return bands


def _model(p, s):
    """Pole pair plus constant at s, shape s.shape, and its derivatives (shape s.shape + (8,))."""
    w, z = p[0], p[1]
    a, b, c = p[2] + 1j * p[3], p[4] + 1j * p[5], p[6] + 1j * p[7]
    D = s * s + 2 * z * w * s + w * w
    N = a + b * s
    one = np.ones_like(s)
    dH = np.stack([-N / D**2 * (2 * z * s + 2 * w), -N / D**2 * (2 * w * s), 1 / D, 1j / D, s / D, 1j * s / D,
                   one, 1j * one], axis=-1)
    return N / D + c, dH


def _fit_band(frf: FrequencyResponse, k: int, band):
    f, H, std = frf.frequency_hz, frf.response[:, k], frf.std[:, k]
    sel = (f >= band[0]) & (f <= band[1])
    if np.count_nonzero(sel) < 6:
        raise ParameterError(f"band {band} Hz holds {np.count_nonzero(sel)} FRF points; at least 6 are needed "
                             "(widen the band or refine the resolution)")
    fb, Hs, ws = f[sel], H[sel], 1.0 / std[sel]
    s = 2j * math.pi * (fb[:, None] + frf.kernel_offsets_hz[None, :])  # the kernel's sample points
    cw = frf.kernel_weights
    i = np.argmax(np.abs(Hs))
    w0 = 2 * math.pi * fb[i]
    z0 = max((band[1] - band[0]) / (10 * fb[i]), 1e-3)
    _, d0 = _model(np.array([w0, z0, 0, 0, 0, 0, 0, 0]), s)  # the model is linear in a, b, c
    A = np.einsum("fq,q,fqk->fk", np.ones(s.shape), cw, d0[..., [2, 4, 6]])
    coef = np.linalg.lstsq(A * ws[:, None], Hs * ws, rcond=None)[0]
    p0 = np.array([w0, z0, coef[0].real, coef[0].imag, coef[1].real, coef[1].imag, coef[2].real, coef[2].imag])
    scale = np.abs(p0) + 1e-12 * np.max(np.abs(p0))

    def res(q):
        e = ((_model(q * scale, s)[0] @ cw) - Hs) * ws
        return np.concatenate([e.real, e.imag])

    def jac(q):
        J = np.einsum("fqk,q->fk", _model(q * scale, s)[1], cw) * ws[:, None] * scale
        return np.vstack([J.real, J.imag])

    out = scipy.optimize.least_squares(res, p0 / scale, jac=jac, method="lm", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    if not out.success:
        raise SolverError(f"modal fit in band {band} Hz did not converge: {out.message}")
    p = out.x * scale
    J = jac(out.x) / scale
    cov = np.linalg.inv(J.T @ J)
    return (p[0] / (2 * math.pi), math.sqrt(cov[0, 0]) / (2 * math.pi), p[1], math.sqrt(cov[1, 1]),
            float(np.sum(out.fun**2)) / max(2 * fb.size - 8, 1))


def modal_peaks(frf: FrequencyResponse, *, bands=None, n_peaks: int = 4, output: int | str = 0,
                f_min: float = 0.0) -> ModalPeaks:
    """Natural frequencies and damping ratios, with standard deviations, from an FRF estimate.

    Parameters
    ----------
    frf : FrequencyResponse
    bands : sequence of (float, float), optional
        Frequency bands [Hz], one resonance each. Default: around the ``n_peaks`` most prominent
        peaks of |H|, each 5 half-power bandwidths wide (at least 20 bins).
    n_peaks : int
        Peaks to find when ``bands`` is not given.
    output : int or str
        Which output's FRF (index or name).
    f_min : float
        Ignore peaks below this frequency [Hz] (e.g. the rigid-body roll-off).
    """
    if not isinstance(frf, FrequencyResponse):
        raise ParameterError(f"frf must be a FrequencyResponse, got {type(frf).__name__}")
    k = frf.output_names.index(output) if isinstance(output, str) and output in frf.output_names else output
    if not isinstance(k, (int, np.integer)) or not 0 <= k < frf.response.shape[1]:
        raise ParameterError(f"output must be an index or one of {list(frf.output_names)}, got {output!r}")
    if bands is None:
        bands = _auto_bands(frf, k, n_peaks, f_min)
    rows = [_fit_band(frf, k, tuple(map(float, b))) for b in bands]
    r = np.array(rows) if rows else np.zeros((0, 5))
    return ModalPeaks(frequency_hz=r[:, 0], frequency_std_hz=r[:, 1], damping_ratio=r[:, 2], damping_std=r[:, 3],
                      bands=np.array(bands, float).reshape(-1, 2), chi_square=r[:, 4])
