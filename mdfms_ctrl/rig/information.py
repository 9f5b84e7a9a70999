"""What a record can tell about the arm: the checks made before and after a fit.

A calibration is only as good as the information its records carry. Before the fit, each record is
checked (:func:`record_information`), on the design's model driven by the record's own measured
slider motion (:mod:`~mdfms_ctrl.rig.response`):

- the slider moved: its travel is at least :data:`ENCODER_STEPS` of the encoder's steps;
- the strain varies, and its level in the fitted band is one the gauge's range can explain: within
  ``1 / GAUGE_RANGE`` to :data:`GAUGE_RANGE` of the design's prediction for that motion (a record in
  microstrain is 10^6 times it, a channel of another signal anything);
- each of the lowest modes is excited: its predicted strain against the gauge's noise floor (the
  median power spectral density above the fitted band, where the arm has no mode it is fitted to),
  a signal-to-noise ratio per mode; no mode over :data:`MIN_SNR` and the record tells nothing.

A record that fails is refused (:func:`refuse_uninformative`: one line with the reason, a
:class:`~mdfms_ctrl.errors.ParameterError`), and so is one whose strain the best arm of the fit's
first search does not explain (:data:`MIN_START_VAF` of its variance: noise, or another rig's
record). A mode under :data:`MIN_SNR` has its damping held, a parameter the record has no
sensitivity to (a zero column of the Fisher information, :func:`fisher_information`) is held before
the fit; after it, the identification checks that the fit converged and that its residuals are near
the gauge's noise (:data:`RESIDUAL_NOISE_RATIO`), and says so where they are not.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from ..errors import ParameterError
from ..model.plant import CoupledModel
from .records import Record
from .response import Channels, ModeResponses, predict, prepare, quantum

__all__ = [
    "ENCODER_STEPS",
    "GAUGE_RANGE",
    "MIN_SNR",
    "MIN_START_VAF",
    "NOT_SEPARABLE",
    "RESIDUAL_NOISE_RATIO",
    "RecordInformation",
    "explained_variance",
    "fisher_information",
    "record_information",
    "refuse_uninformative",
]

ENCODER_STEPS = 10
"""The least travel of the slider, in encoder steps, that moves the arm measurably."""

GAUGE_RANGE = 10.0
"""The most the gauge's gain may differ from the design's 1 (either way): the fit's bound on
``gauge.strain_gain`` (a gauge's gain is known to about 10 %; ten times is a wrong unit)."""

MIN_SNR = 3.0
"""A mode whose predicted strain is under this multiple of the gauge's noise (RMS in the fitted
band) is not excited by the record: its damping is held."""

MIN_START_VAF = 50.0
"""The share (%) of the strain's variance the best arm of the first search must explain: below it
the strain does not follow the slider's motion on any arm the design can be calibrated to."""

RESIDUAL_NOISE_RATIO = 3.0
"""A fit whose strain residual is over this multiple of the gauge's noise leaves something the
model does not explain (said in the result's warnings)."""

NOT_SEPARABLE = 0.95
"""Correlation above which two estimates may be not separable by the records."""


@dataclass(frozen=True)
class RecordInformation:
    """What one record can tell (module docstring).

    Attributes
    ----------
    source
        The record's source.
    travel_m, encoder_step_m
        The slider's peak-to-peak travel and the encoder's step read off the record, m.
    strain_level
        The strain's RMS in the fitted band over the design's prediction for the recorded motion
        (the gauge's gain the record implies, to its order); None without a strain channel.
    noise_rms
        The strain's noise in the fitted band: the gauge's (from the spectrum above the band) and
        what the encoder's quantisation drives through the model; None without a strain.
    mode_snr
        Each of the lowest modes' predicted strain RMS over ``noise_rms``.
    reason
        Why the record tells nothing about the arm (None: it is informative).
    """

    source: str
    travel_m: float
    encoder_step_m: float
    strain_level: float | None
    noise_rms: float | None
    mode_snr: tuple[float, ...]
    reason: str | None

    def as_json(self) -> dict[str, Any]:
        """Plain JSON values (the identification's ``information``)."""
        return {"record": self.source, "travel_m": self.travel_m,
                "encoder_step_m": self.encoder_step_m, "strain_level": self.strain_level,
                "noise_rms": self.noise_rms, "mode_snr": list(self.mode_snr),
                "informative": self.reason is None, "reason": self.reason}


def _noise_rms(strain: NDArray, dt: float, cutoff_hz: float) -> float:
    """The gauge's noise RMS in ``[0, cutoff_hz]``: the median of the strain's one-sided power
    spectral density above the cutoff (white noise assumed), over the band."""
    fs = 1.0 / dt
    f, psd = signal.welch(strain - np.mean(strain), fs=fs,
                          nperseg=int(min(4096, max(64, len(strain) // 8))))
    above = psd[f > max(cutoff_hz, 0.5 * f[-1])]
    floor = float(np.median(above)) if len(above) else float(np.median(psd))
    return math.sqrt(max(floor, 0.0) * min(cutoff_hz, 0.5 * fs))


def _quantisation_rms(record: Record, model: CoupledModel, step: float, cutoff_hz: float
                      ) -> float:
    """The strain the encoder's quantisation of the slider's position drives through the model:
    the response to a uniform error of +/- half a step, filtered as the fit filters the position
    (an error in the fit's input, which the residual keeps however good the model)."""
    if step == 0:
        return 0.0
    rng = np.random.default_rng(0)
    error = step * rng.uniform(-0.5, 0.5, len(record.t))
    shaken = prepare(dataclasses.replace(record, slider_pos=error, tip_accel=None),
                     cutoff_hz=cutoff_hz, integrate_hz=cutoff_hz)
    return float(np.std(predict(model, shaken, 1.0, ModeResponses(), 0)["root_strain"]))


def _unit_hint(level: float) -> str:
    for factor, unit in ((1e6, "microstrain"), (1e3, "millistrain"), (1e2, "per cent")):
        if 0.2 * factor <= level <= 5 * factor:
            return f": is it in {unit}? (a record's root_strain is in strain, m/m)"
    return ": a record of another rig, or a column that is not the root strain"


def record_information(channels: Channels, model: CoupledModel, *, modes: int,
                       cutoff_hz: float) -> RecordInformation:
    """What the record behind ``channels`` (prepared for the fit) can tell about the arm of
    ``model`` (the design's), on its lowest ``modes`` modes (module docstring)."""
    record = channels.record
    travel = float(np.ptp(record.slider_pos))
    step = quantum(record.slider_pos)
    where = record.source
    reason = None
    if travel == 0 or travel < ENCODER_STEPS * step:
        reason = (f"{where}: the slider did not move ({travel:.3g} m peak to peak, the encoder's "
                  f"step {step:.3g} m): the record carries no information about the arm")
    level = noise = None
    snr: tuple[float, ...] = ()
    if channels.strain is not None and record.root_strain is not None:
        raw = record.root_strain
        if float(np.ptp(raw)) == 0:
            reason = reason or (f"{where}: root_strain is constant ({raw[0]:.3g}): the gauge is "
                                "not connected, or the column is not the strain")
        else:
            responses = ModeResponses()
            predicted = predict(model, channels, 1.0, responses, 0)["root_strain"]
            spread = float(np.std(predicted))
            level = float(np.std(channels.strain)) / spread if spread > 0 else math.inf
            noise = math.hypot(_noise_rms(raw, record.dt, cutoff_hz),
                               _quantisation_rms(record, model, step, cutoff_hz))
            zeta = model.design.model.damping(model.modes)
            modal = [np.std(g * s * responses(0, channels.y, float(w), z, channels.dt))
                     for w, z, g, s in zip(model.arm_frequencies[:modes], zeta[:modes],
                                           model.modal_coupling[:modes],
                                           model.strain_gain[:modes], strict=True)]
            snr = tuple(float(m * min(level, GAUGE_RANGE) / noise) if noise > 0 else math.inf
                        for m in modal)
            if reason is None and not 1 / GAUGE_RANGE <= level <= GAUGE_RANGE:
                reason = (f"{where}: root_strain is {level:.3g} times what the design predicts "
                          "for the recorded motion, beyond the gauge's range (1/"
                          f"{GAUGE_RANGE:g} to {GAUGE_RANGE:g})" + _unit_hint(level))
            elif reason is None and max(snr) < MIN_SNR:
                reason = (f"{where}: no mode stands above the strain's noise (signal-to-noise "
                          + ", ".join(f"{s:.2g}" for s in snr) + f" for modes 1-{len(snr)}, "
                          f"at least {MIN_SNR:g} needed): the strain is noise, or the record "
                          "does not excite the arm (mdfms-ctrl excite makes a test that does)")
    if (reason is None and record.tip_accel is not None and record.root_strain is None
            and float(np.ptp(record.tip_accel)) == 0):
        reason = (f"{where}: tip_accel_m_s2 is constant ({record.tip_accel[0]:.3g}): the "
                  "accelerometer is not connected")
    return RecordInformation(where, travel, step, level, noise, snr, reason)


def refuse_uninformative(information: Sequence[RecordInformation]) -> None:
    """A :class:`~mdfms_ctrl.errors.ParameterError` with the reason of the first record that
    tells nothing about the arm."""
    for info in information:
        if info.reason is not None:
            raise ParameterError(info.reason)


def explained_variance(measured: NDArray, predicted: NDArray) -> float:
    """The variance of ``measured`` that ``predicted`` accounts for, % (VAF)."""
    spread = float(np.var(measured))
    if spread == 0:
        return 0.0
    return 100.0 * (1.0 - float(np.var(measured - predicted)) / spread)


def fisher_information(jacobian: NDArray) -> tuple[int, NDArray]:
    """The rank of the Fisher information ``J'J`` of residuals ``r(theta)`` with Jacobian
    ``jacobian`` (columns scaled to unit norm: the parameters' units do not matter), and each
    column's norm relative to the largest (0: a parameter the record has no sensitivity to)."""
    norms = np.sqrt(np.sum(jacobian**2, axis=0))
    largest = float(norms.max()) if norms.size else 0.0
    if largest == 0:
        return 0, np.zeros(jacobian.shape[1])
    relative = norms / largest
    scaled = jacobian[:, relative > 0] / norms[relative > 0]
    singular = np.linalg.svd(scaled, compute_uv=False)
    rank = int(np.sum(singular > 1e-8 * singular[0])) if singular.size else 0
    return rank, relative
