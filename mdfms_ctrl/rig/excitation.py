"""Excitation tests for identification: a supply-frequency command that a rig can safely run.

:func:`excitation_test` builds the command (docs/identification.md, section 1): the slider moves
gently (jerk-limited, slow enough for the tip bound) a tenth of a metre into its stroke, the arm is
excited, and the slider returns to where it started and rests so the modes ring down. The
excitation covers a band of +/-40 % around each of the lowest modes of the design (the coupled
plant's, linearised), so that a rig whose modes are that far off is still excited at resonance:

- ``chirp``: one linear sine sweep per band in a smooth window (the first mode's band gets half the
  time: it rings up slowest);
- ``multisine``: per band, 12 lines with Schroeder phases over the band, in a smooth window;
- ``moves``: out-and-back trapezoidal moves of rising acceleration (what an ordinary cycle
  excites: mostly the first mode).

Every segment's amplitude is set from the design's linear model (two-way, ``vf``, the plant's 6
modes) on every rig of the band it must be safe on (first mode 0.6 to 1.4 times the design's,
damped 0.5 % or less): the tip deflection stays under half the ``tip_bound``, the slider within a
quarter of the stroke around the middle, and the command within 80 % of the drive's frequency and
rate limits. The whole test is then run through
the nonlinear Kloss plant of the design, which predicts the stroke used, the peak tip deflection and
the final position; the return move is corrected by that prediction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..checks import check_number
from ..control.moves import FeedforwardController, frequency_command, s_curve_move, trapezoidal_move
from ..errors import ParameterError
from ..model.closed_loop import ClosedLoopResult, Sensors, run_closed_loop
from ..model.parameters import Design
from ..model.plant import build_model, coupled_modes, linear_model

__all__ = ["EXCITATION_KINDS", "ExcitationTest", "excitation_test", "run_test"]

EXCITATION_KINDS = ("chirp", "multisine", "moves")

BAND = 0.4
"""Each mode's band: +/-40 % of its design frequency."""

TIP_SHARE = 0.5
"""The share of the tip bound a segment may use on the design's model."""

LIMIT_SHARE = 0.8
"""The share of the drive's frequency and rate limits the command may use."""

MAX_DURATION = 60.0
"""The longest test, s."""


@dataclass(frozen=True)
class ExcitationTest:
    """An excitation test: the command table and what the design's model predicts of it.

    Attributes
    ----------
    command
        Supply-frequency command in Hz, one sample per ``dt``.
    dt
        The drive's control period, s.
    kind
        ``chirp``, ``multisine`` or ``moves``.
    bands_hz
        The frequency bands excited, ``(low, high)`` per mode.
    modes_hz
        The design's modes the test covers (the coupled plant's, Hz).
    predicted_stroke_m
        ``(lowest, highest)`` slider position predicted on the design's nonlinear plant, m.
    predicted_peak_tip_m
        Largest predicted tip deflection, m.
    predicted_final_position_m
        Predicted slider position at the end, relative to the start, m.
    """

    command: NDArray[np.float64]
    dt: float
    kind: str
    bands_hz: list[tuple[float, float]]
    modes_hz: list[float]
    predicted_stroke_m: tuple[float, float]
    predicted_peak_tip_m: float
    predicted_final_position_m: float

    @property
    def duration(self) -> float:
        """Length of the test, s."""
        return len(self.command) * self.dt

    def as_json(self) -> dict[str, Any]:
        """The ``excite --json`` payload."""
        return {"kind": self.kind, "sample_time_s": self.dt, "duration_s": self.duration,
                "samples": len(self.command), "modes_covered_hz": self.modes_hz,
                "bands_hz": [list(b) for b in self.bands_hz],
                "predicted_stroke_m": list(self.predicted_stroke_m),
                "predicted_peak_tip_m": self.predicted_peak_tip_m,
                "predicted_final_position_m": self.predicted_final_position_m,
                "peak_command_hz": float(np.max(np.abs(self.command))),
                "peak_command_rate_hz_s": float(np.max(np.abs(np.diff(self.command))) / self.dt)}


def _window(n: int) -> NDArray:
    """A smooth window (raised-cosine ends of a fifth of the length each)."""
    t = np.linspace(0.0, 1.0, n)
    edge = 0.2
    w = np.ones(n)
    rising = t < edge
    falling = t > 1 - edge
    w[rising] = 0.5 * (1 - np.cos(np.pi * t[rising] / edge))
    w[falling] = 0.5 * (1 - np.cos(np.pi * (1 - t[falling]) / edge))
    return w


def _segment(kind: str, band: tuple[float, float], duration: float, dt: float) -> NDArray:
    """A unit-amplitude excitation over ``band`` (Hz), windowed, ``duration`` s long."""
    n = max(4, round(duration / dt))
    t = np.arange(n) * dt
    low, high = band
    if kind == "chirp":
        rate = (high - low) / duration
        phase = 2 * math.pi * (low * t + 0.5 * rate * t * t)
        return _window(n) * np.sin(phase)
    lines = np.linspace(low, high, 12)
    k = np.arange(1, len(lines) + 1)
    phases = -math.pi * k * (k - 1) / len(lines)  # Schroeder: a low crest factor
    wave = np.sum(np.sin(2 * math.pi * lines[:, None] * t + phases[:, None]), axis=0)
    return _window(n) * wave / np.max(np.abs(wave))


RIG_SPREAD = (0.6, 0.8, 1.0, 1.2, 1.4)
"""First-mode frequency factors of the rigs a test must be safe on (the +/-40 % band)."""

LOWEST_DAMPING = 0.005
"""The lightest damping a test must be safe with (a rig may be damped less than its design)."""


def _peaks(sys: Any, u: NDArray) -> tuple[float, float]:
    """Peak |tip deflection| and |slider position| of a discrete model under the input ``u``."""
    x = np.zeros(sys.A.shape[0])
    a, b, c = sys.A, sys.B[:, 0], sys.C
    states = np.empty((len(u), len(x)))
    for k, value in enumerate(u):
        x = a @ x + b * value
        states[k] = x
    y = states @ c.T
    return float(np.max(np.abs(y[:, 0]))), float(np.max(np.abs(y[:, 1])))


def _gentle_move(design: Design, drive_model: Any, distance: float, dt: float,
                 tip_bound: float) -> NDArray:
    """The command of a jerk-limited move of ``distance`` whose acceleration keeps the tip within
    the share of the bound on every rig of the band (the gentlest of a few that fits)."""
    for accel in (0.5, 0.35, 0.25, 0.18, 0.12, 0.08, 0.05):
        move = s_curve_move(distance, 0.1, accel, accel / 0.6)
        command = frequency_command(drive_model, move, dt, math.ceil(move.duration / dt) + 1)
        if _scale(command, design, dt, tip_bound, excursion=math.inf) >= 1.0:
            return command
    raise ParameterError(f"--tip-bound {tip_bound:g} m: even a 0.05 m/s^2 move bends the arm "
                         "past half of it on a soft rig; raise --tip-bound")


def _scale(segment: NDArray, design: Design, dt: float, tip_bound: float, *,
           excursion: float) -> float:
    """The largest amplitude (Hz) of a unit segment within the tip, stroke and drive limits, on
    every rig of the band (:data:`RIG_SPREAD`, damped :data:`LOWEST_DAMPING` at most)."""
    damping = min(design.model.damping_ratio, LOWEST_DAMPING)
    # the response to the segment and 3 s of ring-down after it
    u = np.concatenate([segment, np.zeros(round(3.0 / dt))])
    peak_tip = peak_pos = 0.0
    for factor in RIG_SPREAD:
        rig = design.replace(**{"arm.youngs_modulus": design.arm.youngs_modulus * factor**2,
                                "model.damping_ratio": damping, "model.mode_damping": [damping]})
        model = build_model(rig, modes=6, coupling="two-way", torque_law="vf")
        sys = linear_model(model, supply_freq=0.0, dt=dt)[["tip_deflection", "slider_pos"],
                                                         "supply_freq"]
        tip, pos = _peaks(sys, u)
        peak_tip, peak_pos = max(peak_tip, tip), max(peak_pos, pos)
    drive = design.drive
    limits = [LIMIT_SHARE * drive.max_frequency / max(np.max(np.abs(segment)), 1e-12),
              LIMIT_SHARE * drive.max_frequency_rate * dt / max(np.max(np.abs(np.diff(segment))),
                                                                1e-12),
              TIP_SHARE * tip_bound / max(peak_tip, 1e-15),
              excursion / max(peak_pos, 1e-15)]
    return float(min(limits))


def excitation_test(design: Design, *, kind: str = "chirp", duration: float = 40.0,
                    dt: float = 0.005, tip_bound: float = 10e-3, modes: int = 3
                    ) -> ExcitationTest:
    """Build the excitation test of a design (module docstring).

    Parameters
    ----------
    design
        The nominal design (its modes set the bands, its model the amplitudes).
    kind
        ``chirp``, ``multisine`` or ``moves``.
    duration
        Length of the test, s (at most 60 s); the excitation gets what the moves to the middle and
        back and a 3 s ring-down leave.
    dt
        The drive's control period, s.
    tip_bound
        The largest tip deflection allowed, m (the design's model keeps half of it).
    modes
        How many of the lowest modes to cover (1 to 3).
    """
    if kind not in EXCITATION_KINDS:
        raise ParameterError(f"--kind {kind!r} is not one of " + ", ".join(EXCITATION_KINDS))
    duration = check_number("--duration", duration, "s", low=10.0, high=MAX_DURATION)
    dt = check_number("--ts", dt, "s", low=5e-4, high=0.02)
    tip_bound = check_number("--tip-bound", tip_bound, "m", low=0, low_open=True, high=0.5)
    if isinstance(modes, bool) or modes not in (1, 2, 3):
        raise ParameterError(f"modes = {modes!r} must be 1, 2 or 3")
    plant_modes = coupled_modes(build_model(design, modes=6, coupling="two-way",
                                            torque_law="vf"), 0.0)
    covered = [f for f, _z in plant_modes[:modes]]
    drive_model = build_model(design, modes=2, coupling="two-way", torque_law="kloss")
    offset = min(0.1, 0.25 * design.screw.length)
    go = _gentle_move(design, drive_model, offset, dt, tip_bound)
    settle = np.zeros(round(0.5 / dt))
    ring_down = 3.0
    budget = duration - 2 * (len(go) * dt + 0.5) - ring_down
    if budget < 4.0:
        raise ParameterError(f"--duration {duration:g} s leaves {budget:.3g} s to excite the arm "
                             "after the moves to the middle and back: give at least "
                             f"{duration - budget + 4:.3g} s")
    bands = [(f * (1 - BAND), f * (1 + BAND)) for f in covered]
    if kind == "moves":
        pieces = _moves_segment(design, dt, budget, tip_bound,
                                distance=min(0.05, design.screw.length - 2 * offset))
    else:
        weights = np.array([2.0, 1.0, 1.0][:modes])  # the first mode rings slowest: more time
        times = budget * weights / weights.sum()
        pieces = []
        for band, seconds in zip(bands, times, strict=True):
            unit = _segment(kind, band, seconds, dt)
            pieces.append(unit * _scale(unit, design, dt, tip_bound, excursion=0.6 * offset))
    excitation = np.concatenate(pieces)
    head = np.concatenate([go, settle, excitation, settle])
    # where the slider is at the end of the excitation, on the design's nonlinear plant
    predicted = run_test(design, head, dt, extra=0.0)
    position = float(predicted.series["slider_pos"][-1])
    ret = _gentle_move(design, drive_model, -position, dt, tip_bound)
    command = np.concatenate([head, ret, np.zeros(round(ring_down / dt))])
    final = run_test(design, command, dt, extra=0.0)
    pos = final.series["slider_pos"]
    return ExcitationTest(command=command, dt=dt, kind=kind, bands_hz=bands, modes_hz=covered,
                          predicted_stroke_m=(float(pos.min()), float(pos.max())),
                          predicted_peak_tip_m=float(np.max(np.abs(
                              final.series["tip_deflection"]))),
                          predicted_final_position_m=float(pos[-1]))


def _moves_segment(design: Design, dt: float, budget: float, tip_bound: float, *,
                   distance: float) -> list[NDArray]:
    """Out-and-back moves of rising acceleration from the offset, each within the tip bound."""
    model = build_model(design, modes=2, coupling="two-way", torque_law="kloss")
    pieces: list[NDArray] = []
    used = 0.0
    for accel in (0.04, 0.07, 0.1, 0.15, 0.2, 0.3, 0.5, 0.75, 1.0):
        pair = []
        for step in (distance, -distance):
            move = trapezoidal_move(step, 0.15, accel)
            pair.append(frequency_command(model, move, dt, math.ceil(move.duration / dt) + 1))
            pair.append(np.zeros(round(1.5 / dt)))
        segment = np.concatenate(pair)
        if _scale(segment, design, dt, tip_bound, excursion=math.inf) < 1.0:
            break  # this acceleration would bend the arm past the bound
        if used + len(segment) * dt > budget:
            break
        pieces.append(segment)
        used += len(segment) * dt
    if not pieces:
        raise ParameterError("even a 0.04 m/s^2 move bends the arm past half of --tip-bound on a "
                             "soft rig: raise it")
    return pieces


def run_test(design: Design, command: NDArray, dt: float, *, sensors: Sensors | None = None,
             extra: float = 0.0) -> ClosedLoopResult:
    """Run a command table open loop on a design's nonlinear plant (6 modes, two-way, Kloss), as
    the rig would: the result's recorder channels make a record
    (:func:`~mdfms_ctrl.rig.records.record_from_result`)."""
    plant = build_model(design, modes=6, coupling="two-way", torque_law="kloss")
    return run_closed_loop(plant, FeedforwardController(command, dt), target=0.0,
                           duration=len(command) * dt + extra, sensors=sensors or Sensors(),
                           name="excitation test")
