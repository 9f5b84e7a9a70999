"""The arm's response to a record's measured slider motion: the model the identification fits.

The arm's rows of the two-way equations (docs/model.md, section 4), with ``y = r phi`` the slider's
position the encoder measures::

    eta_i'' + 2 zeta_i w_i eta_i' + w_i^2 eta_i = -g_i y''
    root_strain = k sum_i s_i eta_i,          tip_accel = y'' + sum_i t_i eta_i''

(``w_i``, ``g_i``, ``s_i``, ``t_i``: the model's arm frequencies, modal coupling, strain and tip
gains; ``k`` the strain gauge's gain and sign). The motor, the drive and the friction act on the arm
only through ``y``: the strain and the accelerometer are exact linear responses to the measured
motion, whatever the torque law. Per mode, ``eta_i = -g_i s^2 / (s^2 + 2 zeta_i w_i s + w_i^2) y`` is
a proper filter of the sampled position (first-order hold); the accelerometer is compared through a
second-order filter applied to both sides (:func:`prepare`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from ..model.plant import CoupledModel
from .records import Record

__all__ = ["PLANT_MODES", "Channels", "ModeResponses", "autocorrelation_time", "measured_channels",
           "mode_filter", "predict", "prepare", "quantum"]

PLANT_MODES = 6
"""Modes of the fitted model: the simulated plant's (MoveSpec.plant_modes)."""


def foh(num: Sequence[float], den: Sequence[float], dt: float) -> tuple[NDArray, NDArray]:
    """A continuous transfer function discretised with a first-order hold of its input."""
    b, a, _ = signal.cont2discrete((np.asarray(num, float), np.asarray(den, float)), dt,
                                   method="foh")
    return np.atleast_1d(np.squeeze(b)), np.asarray(a, float)


@dataclass
class Channels:
    """One record prepared for the fit."""

    record: Record
    y: NDArray
    strain: NDArray | None
    accel_filtered: NDArray | None
    drive: NDArray | None = None  # s^2 L(s) y, the filtered slider acceleration
    step: int = 1  # every step-th sample of the record (a decimated copy for the grid search)

    @property
    def dt(self) -> float:
        return self.record.dt * self.step

    def decimated(self, step: int) -> Channels:
        """Every ``step``-th sample (the channels are low-passed already)."""
        def cut(x: NDArray | None) -> NDArray | None:
            return None if x is None else x[::step]

        return Channels(record=self.record, y=self.y[::step], strain=cut(self.strain),
                         accel_filtered=cut(self.accel_filtered), drive=cut(self.drive),
                         step=self.step * step)


def prepare(record: Record, cutoff_hz: float, integrate_hz: float) -> Channels:
    """The channels as the fit compares them (state-variable filters, the same on both sides).

    The strain and the position go through one 4th-order Butterworth low-pass ``L(s)`` above the
    fitted band: for the linear arm ``L strain = G (L y)`` still holds, and the encoder's
    quantisation steps above the band no longer drive the model (an error in the input that biased
    the gauge's gain and the damping low by 7 % on a stiff, well-damped rig). The accelerometer is
    integrated twice with a high-pass, ``H(s) = 1 / (s + w0)^2`` (``w0`` below the band), and
    compared with the model driven by ``s^2 H(s) y``: a filter of the position with unit gain at
    high frequency (``s^2 L(s) y`` amplified the 7.7 um encoder steps to metres per second
    squared).
    """
    dt = record.dt
    wc = 2 * math.pi * min(cutoff_hz, 0.2 / dt)
    num, den = signal.butter(4, wc, analog=True)
    lowpass = foh(num, den, dt)
    y = signal.lfilter(*lowpass, hold_compensated(record.slider_pos))
    strain = None if record.root_strain is None else signal.lfilter(*lowpass, record.root_strain)
    accel = None
    drive = None
    if record.tip_accel is not None:
        w0 = 2 * math.pi * integrate_hz
        den2 = [1.0, 2 * w0, w0 * w0]
        accel = signal.lfilter(*foh([1.0], den2, dt), hold_compensated(record.tip_accel))
        drive = signal.lfilter(*foh([1.0, 0.0, 0.0], den2, dt),
                               hold_compensated(record.slider_pos))
    return Channels(record=record, y=y, strain=strain, accel_filtered=accel, drive=drive)


def mode_filter(w: float, zeta: float, dt: float) -> tuple[NDArray, NDArray]:
    """``s^2 / (s^2 + 2 zeta w s + w^2)`` discretised with a first-order hold of its input.

    The FOH equivalent of ``x' = A x + B u, y = C x + D u`` (Franklin, Powell and Workman, Digital
    Control, section 6.3.2): with ``Phi = exp(A T)``, ``M = A^-1 (Phi - I)``, ``G1 = M B`` and
    ``G2 = A^-1 (M - T I) B / T``, the state ``xi = x - G2 u`` obeys ``xi+ = Phi xi + (G1 + (Phi -
    I) G2) u`` and ``y = C xi + (D + C G2) u``; ``Phi`` of the damped oscillator is written out
    (``exp`` of a 2x2 matrix), and so is the 2x2 transfer function. Equal to
    ``scipy.signal.cont2discrete(..., method="foh")`` to 1e-15, at a hundredth of its cost. Its
    input is compensated for the hold first (:func:`hold_compensated`).
    """
    wd = w * math.sqrt(1.0 - zeta * zeta)
    decay = math.exp(-zeta * w * dt)
    cos, sin = math.cos(wd * dt), math.sin(wd * dt)
    phi = decay * np.array([[cos + zeta * w / wd * sin, sin / wd],
                            [-w * w / wd * sin, cos - zeta * w / wd * sin]])
    inverse = np.array([[-2 * zeta / w, -1.0 / (w * w)], [1.0, 0.0]])  # A^-1
    b = np.array([0.0, 1.0])
    c = np.array([-w * w, -2 * zeta * w])  # s^2 / D = 1 - (2 zeta w s + w^2) / D
    m = inverse @ (phi - np.eye(2))
    g1 = m @ b
    g2 = inverse @ (m - dt * np.eye(2)) @ b / dt
    bt = g1 + (phi - np.eye(2)) @ g2
    d = 1.0 + c @ g2
    a1, a2 = -(phi[0, 0] + phi[1, 1]), phi[0, 0] * phi[1, 1] - phi[0, 1] * phi[1, 0]
    adj = np.array([[-phi[1, 1], phi[0, 1]], [phi[1, 0], -phi[0, 0]]])
    num = d * np.array([1.0, a1, a2]) + np.array([0.0, c @ bt, c @ adj @ bt])
    return num, np.array([1.0, a1, a2])


def hold_compensated(x: NDArray) -> NDArray:
    """Samples of a smooth signal made fit for a first-order hold.

    Linear interpolation between samples attenuates a component at ``f`` by ``sinc^2(f T) ~ 1 -
    (2 pi f T)^2 / 12`` (0.8 % at 50 Hz and 1 kHz: enough to bias the gauge's gain by 0.26 %); the
    centred filter ``[-1/12, 7/6, -1/12]``, whose gain is ``1 + (2 pi f T)^2 / 12 + ...``, cancels
    it to fourth order (measured: the exact parameters' best-fitting gain 1.0026 -> 1.0006).
    """
    out = np.array(x, dtype=float)
    out[1:-1] = (7.0 / 6.0) * x[1:-1] - (x[:-2] + x[2:]) / 12.0
    return out


class ModeResponses:
    """Each mode's response ``s^2 / D_i(s)`` to a record's input, cached by ``(w_i, zeta_i)``: a
    change of one damping ratio (a Jacobian column) refilters one mode, not six."""

    def __init__(self, size: int = 96) -> None:
        self._cache: dict[tuple, NDArray] = {}
        self._size = size

    def __call__(self, key: int, signal_in: NDArray, w: float, zeta: float, dt: float) -> NDArray:
        index = (key, w, zeta)
        out = self._cache.get(index)
        if out is None:
            if len(self._cache) >= self._size:
                self._cache.pop(next(iter(self._cache)))
            out = self._cache[index] = signal.lfilter(*mode_filter(w, zeta, dt), signal_in)
        return out


def predict(model: CoupledModel, channels: Channels, gauge: float, responses: ModeResponses,
             index: int) -> dict[str, NDArray]:
    """The model's strain (with gain ``gauge``) and filtered tip acceleration for one record."""
    zeta = model.design.model.damping(model.modes)
    out: dict[str, NDArray] = {}
    modes = list(zip(model.arm_frequencies, zeta, model.modal_coupling, strict=True))
    if channels.strain is not None:
        strain = np.zeros_like(channels.y)
        for (w, z, g), s in zip(modes, model.strain_gain, strict=True):
            strain -= (g * s) * responses(2 * index, channels.y, float(w), z, channels.dt)
        out["root_strain"] = gauge * strain
    if channels.accel_filtered is not None:
        assert channels.drive is not None
        accel = channels.drive.copy()
        for (w, z, g), t in zip(modes, model.tip_gain, strict=True):
            accel -= (g * t) * responses(2 * index + 1, channels.drive, float(w), z, channels.dt)
        out["tip_accel"] = accel
    return out


def measured_channels(channels: Channels) -> dict[str, NDArray]:
    out = {}
    if channels.strain is not None:
        out["root_strain"] = channels.strain
    if channels.accel_filtered is not None:
        out["tip_accel"] = channels.accel_filtered
    return out



def autocorrelation_time(r: NDArray, max_lag: int = 2000) -> float:
    """``1 + 2 sum rho_k`` of a residual, summed until the autocorrelation first drops below 0."""
    r = r - r.mean()
    n = len(r)
    spectrum = np.fft.rfft(r, 2 * n)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[: min(max_lag, n)]
    if acf[0] <= 0:
        return 1.0
    rho = acf / acf[0]
    below = np.flatnonzero(rho[1:] <= 0)
    stop = int(below[0]) + 1 if len(below) else len(rho)
    return float(max(1.0, 1 + 2 * np.sum(rho[1:stop])))


def quantum(position: NDArray) -> float:
    """The encoder's step, read off the record (the smallest change that recurs), m."""
    steps = np.abs(np.diff(position))
    steps = steps[steps > 0]
    return float(np.percentile(steps, 5)) if len(steps) else 0.0
