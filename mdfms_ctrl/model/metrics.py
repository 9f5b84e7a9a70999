"""Move metrics with exact definitions (docs/controllers.md, section "Metrics").

All metrics are computed from the recorded series on the simulation's internal grid (1 ms or finer):

``move_time``
    The first time after which the slider stays within ``position_tol`` (0.1 mm) of the target and
    below ``velocity_tol`` (1 mm/s), to the end of the run. ``None`` if it never does.
``residual_vibration``
    The largest ``|tip deflection|`` from ``move_time`` to ``move_time + 2 s`` (to the end of the run
    if that comes first; ``residual_window_complete`` says which). ``None`` without a move time.
``settling_time``
    The first time after which the slider stays within ``position_tol`` of the target and below
    ``velocity_tol`` and ``|tip deflection|`` stays below ``tip_tol`` (0.1 mm), to the end of a run
    that lasts at least 2 s beyond it; ``None`` if it never settles, or if the run ends less than 2 s
    after.
``peak_tip_deflection``, ``peak_torque``, ``peak_slip_speed``, ``peak_slip_ratio``
    Largest absolute values over the run; the slip ratio is the slip speed over the critical slip
    speed (above 1 the motor runs beyond its breakdown torque).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from numpy.typing import NDArray

__all__ = ["MoveMetrics", "Tolerances", "first_time_staying", "move_metrics"]

RESIDUAL_WINDOW = 2.0
"""Seconds after the move time over which residual vibration is measured, and that a run must last
beyond the settling time."""


@dataclass(frozen=True)
class Tolerances:
    """Settling tolerances (SI)."""

    position: float = 1e-4
    velocity: float = 1e-3
    tip: float = 1e-4


@dataclass(frozen=True)
class MoveMetrics:
    """Metrics of one rest-to-rest move (SI units; ``None`` where undefined)."""

    move_time: float | None
    residual_vibration: float | None
    residual_window_complete: bool
    settling_time: float | None
    peak_tip_deflection: float
    peak_torque: float
    peak_slip_speed: float
    peak_slip_ratio: float
    final_position_error: float

    def as_json(self) -> dict[str, float | bool | None]:
        """The metrics with their units in the keys (``move_time_s``, ``residual_vibration_m``)."""
        units = {"move_time": "s", "residual_vibration": "m", "settling_time": "s",
                 "peak_tip_deflection": "m", "peak_torque": "n_m", "peak_slip_speed": "rad_s",
                 "final_position_error": "m"}
        return {(f"{k}_{units[k]}" if k in units else k): v for k, v in asdict(self).items()}


def first_time_staying(t: NDArray[np.float64], ok: NDArray[np.bool_]) -> float | None:
    """The first time after which ``ok`` holds to the end of ``t``; ``None`` if it fails at the end."""
    if len(ok) == 0 or not ok[-1]:
        return None
    bad = np.nonzero(~ok)[0]
    if len(bad) == 0:
        return float(t[0])
    return float(t[bad[-1] + 1])


def move_metrics(
    t: NDArray[np.float64],
    slider_pos: NDArray[np.float64],
    slider_vel: NDArray[np.float64],
    tip_deflection: NDArray[np.float64],
    motor_torque: NDArray[np.float64],
    slip_speed: NDArray[np.float64],
    *,
    target: float,
    critical_slip_speed: float,
    tolerances: Tolerances = Tolerances(),
) -> MoveMetrics:
    """Compute :class:`MoveMetrics` from series on a common time grid (definitions above)."""
    in_place = (np.abs(slider_pos - target) < tolerances.position) & (
        np.abs(slider_vel) < tolerances.velocity)
    move_time = first_time_staying(t, in_place)
    residual = None
    complete = False
    if move_time is not None:
        window = (t >= move_time) & (t <= move_time + RESIDUAL_WINDOW)
        residual = float(np.max(np.abs(tip_deflection[window])))
        complete = bool(t[-1] >= move_time + RESIDUAL_WINDOW)
    settled = in_place & (np.abs(tip_deflection) < tolerances.tip)
    settling = first_time_staying(t, settled)
    if settling is not None and t[-1] < settling + RESIDUAL_WINDOW:
        settling = None
    return MoveMetrics(
        move_time=move_time,
        residual_vibration=residual,
        residual_window_complete=complete,
        settling_time=settling,
        peak_tip_deflection=float(np.max(np.abs(tip_deflection))),
        peak_torque=float(np.max(np.abs(motor_torque))),
        peak_slip_speed=float(np.max(np.abs(slip_speed))),
        peak_slip_ratio=float(np.max(np.abs(slip_speed)) / critical_slip_speed),
        final_position_error=float(slider_pos[-1] - target),
    )
