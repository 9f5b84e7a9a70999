"""Rest-to-rest slider moves and the supply-frequency commands that make the slider follow them.

A :class:`Move` is a position profile ``y(t)`` (with ``y'`` and ``y''``) from 0 to ``distance``:

- :func:`trapezoidal_move`: the fastest profile under ``v_max`` and ``a_max`` (triangular when the
  distance is too short to reach ``v_max``);
- :func:`s_curve_move`: the trapezoid averaged over a window ``t_j = a_max / j_max``, which limits the
  jerk to ``j_max`` and keeps ``v_max`` and ``a_max``; it is ``t_j`` longer.

:func:`frequency_command` turns a move into supply-frequency samples through the drive model, with
slip compensation (docs/notes, note 3): over sample ``k`` the shaft must turn at the mean
speed ``omega_k = (y(t_k+1) - y(t_k)) / (r dt)`` and deliver the torque
``M_k = J_M (omega'_k) + M_fz sign(omega_k)``, so the drive is commanded the synchronous speed
``omega_k + omega_sl(M_k)``, where ``omega_sl`` inverts the torque law (``M / k_vf`` for ``vf``, the
small root of the Kloss curve for ``kloss``). :class:`FeedforwardController` plays such a command back.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..checks import check_array, check_integer, check_number
from ..errors import ParameterError
from ..model.closed_loop import Measurement
from ..model.plant import CoupledModel
from ..model.simulate import FixedStepIntegrator, steps_per_sample

__all__ = [
    "MAX_COMMAND_SAMPLES",
    "MAX_MOVE_DURATION",
    "FeedforwardController",
    "Move",
    "PlantResponse",
    "frequency_command",
    "s_curve_move",
    "simulated_response",
    "simulated_strain",
    "slip_speed_for_torque",
    "trapezoidal_move",
]


MAX_COMMAND_SAMPLES = 2_000_000
"""The most samples a command may hold (an hour at 2 ms is 1.8 million): a cap against requests
that would need gigabytes."""

MAX_MOVE_DURATION = 3600.0
"""The longest move, s: the seed's screw crosses its stroke in seconds; an hour is a typing slip."""


@dataclass(frozen=True)
class Move:
    """A rest-to-rest move: position, velocity and acceleration as functions of time.

    Attributes
    ----------
    distance
        Travel in m (signed).
    duration
        Time from the start to rest at the target, s.
    position, velocity, acceleration
        Vectorised functions of time (s) in m, m/s, m/s^2; constant outside ``[0, duration]``.
    name
        Description, e.g. ``"trapezoid"``.
    """

    distance: float
    duration: float
    position: Callable[[ArrayLike], NDArray[np.float64]]
    velocity: Callable[[ArrayLike], NDArray[np.float64]]
    acceleration: Callable[[ArrayLike], NDArray[np.float64]]
    name: str = "move"


def _check_move_args(distance: float, v_max: float, a_max: float) -> tuple[float, float, float]:
    distance = check_number("distance", distance, "m")
    v_max = check_number("v_max", v_max, "m/s", low=0, low_open=True)
    a_max = check_number("a_max", a_max, "m/s^2", low=0, low_open=True)
    if distance == 0:
        raise ParameterError("distance = 0 m: a move needs a non-zero distance")
    t_a, t_c, _ = _trapezoid_pieces(distance, v_max, a_max)
    if 2 * t_a + t_c > MAX_MOVE_DURATION:
        raise ParameterError(
            f"the move of distance = {distance:g} m at v_max = {v_max:g} m/s, a_max = {a_max:g} "
            f"m/s^2 lasts {2 * t_a + t_c:.3g} s: at most {MAX_MOVE_DURATION:g} s allowed")
    return distance, v_max, a_max


def _trapezoid_pieces(distance: float, v_max: float, a_max: float) -> tuple[float, float, float]:
    """Acceleration time, cruise time and peak speed of the trapezoid (for |distance|)."""
    d = abs(distance)
    if d >= v_max * v_max / a_max:
        t_a = v_max / a_max
        return t_a, (d - v_max * t_a) / v_max, v_max
    v_peak = math.sqrt(d * a_max)
    return v_peak / a_max, 0.0, v_peak


def trapezoidal_move(distance: float, v_max: float, a_max: float) -> Move:
    """The trapezoidal-velocity move under ``v_max`` (m/s) and ``a_max`` (m/s^2)."""
    distance, v_max, a_max = _check_move_args(distance, v_max, a_max)
    t_a, t_c, v_p = _trapezoid_pieces(distance, v_max, a_max)
    sign = math.copysign(1.0, distance)
    a = v_p / t_a
    t1, t2 = t_a, t_a + t_c
    total = 2 * t_a + t_c

    def acceleration(t: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(t, dtype=float)
        return sign * np.where((t >= 0) & (t < t1), a, np.where((t >= t2) & (t < total), -a, 0.0))

    def velocity(t: ArrayLike) -> NDArray[np.float64]:
        t = np.clip(np.asarray(t, dtype=float), 0, total)
        return sign * np.minimum.reduce([a * t, np.full_like(t, v_p), a * (total - t)])

    def position(t: ArrayLike) -> NDArray[np.float64]:
        t = np.clip(np.asarray(t, dtype=float), 0, total)
        rise = 0.5 * a * t**2
        cruise = 0.5 * a * t1**2 + v_p * (t - t1)
        fall = abs(distance) - 0.5 * a * (total - t) ** 2
        return sign * np.where(t < t1, rise, np.where(t < t2, cruise, fall))

    return Move(distance=distance, duration=total, position=position, velocity=velocity,
                acceleration=acceleration, name="trapezoid")


def _trapezoid_position_integral(distance: float, v_max: float, a_max: float
                                 ) -> Callable[[ArrayLike], NDArray[np.float64]]:
    """``F(t) = int_0^t y(tau) dtau`` of the trapezoidal move, in closed form (y = 0 before 0)."""
    t_a, t_c, v_p = _trapezoid_pieces(distance, v_max, a_max)
    a = v_p / t_a
    t1, t2 = t_a, t_a + t_c
    total = 2 * t_a + t_c
    d = abs(distance)
    f1 = a * t1**3 / 6
    f2 = f1 + 0.5 * a * t1**2 * (t2 - t1) + 0.5 * v_p * (t2 - t1) ** 2
    f3 = f2 + d * (total - t2) - a * (total - t2) ** 3 / 6

    def integral(t: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(t, dtype=float)
        rise = a * np.clip(t, 0, None) ** 3 / 6
        cruise = f1 + 0.5 * a * t1**2 * (t - t1) + 0.5 * v_p * (t - t1) ** 2
        fall = f2 + d * (t - t2) + a * ((total - t) ** 3 - (total - t2) ** 3) / 6
        after = f3 + d * (t - total)
        out = np.where(t < t1, rise, np.where(t < t2, cruise, np.where(t < total, fall, after)))
        return math.copysign(1.0, distance) * np.where(t < 0, 0.0, out)

    return integral


def s_curve_move(distance: float, v_max: float, a_max: float, j_max: float) -> Move:
    """A jerk-limited (S-curve) move: the trapezoid averaged over ``t_j = a_max / j_max``.

    The moving average of a trapezoidal velocity has trapezoidal acceleration ramps of slope at most
    ``a_max / t_j = j_max``; the distance is unchanged and the move is ``t_j`` longer.
    """
    distance, v_max, a_max = _check_move_args(distance, v_max, a_max)
    j_max = check_number("j_max", j_max, "m/s^3", low=0, low_open=True)
    base = trapezoidal_move(distance, v_max, a_max)
    t_j = a_max / j_max
    integral = _trapezoid_position_integral(distance, v_max, a_max)

    def position(t: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(t, dtype=float)
        return (integral(t) - integral(t - t_j)) / t_j

    def velocity(t: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(t, dtype=float)
        return (base.position(t) - base.position(t - t_j)) / t_j

    def acceleration(t: ArrayLike) -> NDArray[np.float64]:
        t = np.asarray(t, dtype=float)
        return (base.velocity(t) - base.velocity(t - t_j)) / t_j

    return Move(distance=distance, duration=base.duration + t_j, position=position,
                velocity=velocity, acceleration=acceleration, name="s-curve")


def slip_speed_for_torque(model: CoupledModel, torque: NDArray[np.float64]) -> NDArray[np.float64]:
    """Slip speed (rad/s) at which the model's torque law gives ``torque`` (N m).

    ``vf`` and ``seed`` (at its small-slip gradient at the rated frequency): ``M / k_vf``.
    ``kloss``: the small root of ``2 M_b x / (1 + x^2) = M``, ``x = omega_sl / omega_sm``.
    ``dq`` (a linear model on the machine's flux dynamics): ``M / k_vf`` too, its steady state:
    the machine's steady torque is the design's Kloss curve, so its flux equations linearised at
    standstill have the small-slip gradient ``k_vf`` (docs/model.md); the command is the
    quasi-static one, and the flux's lag is the model's to answer.
    """
    c = model.drive
    torque = np.asarray(torque, dtype=float)
    if model.torque_law != "kloss":
        return torque / c.vf_gradient
    tau = torque / (2 * c.breakdown_torque)
    if np.any(np.abs(tau) >= 0.5):
        raise ParameterError(
            f"the move needs {np.abs(torque).max():.3g} N m, beyond the breakdown torque "
            f"{c.breakdown_torque:.3g} N m: lower a_max"
        )
    x = 2 * tau / (1 + np.sqrt(1 - 4 * tau * tau))
    return x * c.critical_slip_speed


def frequency_command(model: CoupledModel, move: Move, dt: float, samples: int, *,
                      friction: bool = True) -> NDArray:
    """Supply-frequency samples (Hz) that make the slider follow ``move`` on ``model``.

    Sample ``k`` is held over ``[k dt, (k + 1) dt)``; the mean shaft speed over it matches the move's
    position increment, and the slip is compensated for the rigid-body torque (module docstring).
    ``friction=False`` leaves the slideway friction out of that torque: the command that makes the
    move on the linear model, which has no friction (a feedback controller's reference).
    """
    dt = check_number("dt", dt, "s", low=0, low_open=True)
    samples = check_integer("samples", samples, low=1, high=MAX_COMMAND_SAMPLES)
    t = np.arange(samples + 1) * dt
    y = move.position(t)
    r = model.ratio
    speed = np.diff(y) / (r * dt)
    v = move.velocity(t)
    accel = np.diff(v) / (r * dt)
    c = model.drive
    torque = c.shaft_inertia * accel + (c.load_torque * np.sign(speed) if friction else 0.0)
    sync = speed + slip_speed_for_torque(model, torque)
    return sync * c.pole_pairs / (2 * math.pi)


class FeedforwardController:
    """Plays back a precomputed supply-frequency command (open loop), then holds zero.

    Parameters
    ----------
    command
        Supply-frequency samples in Hz, one per ``dt``.
    dt
        Sample time in s.
    """

    def __init__(self, command: ArrayLike, dt: float) -> None:
        self.command = check_array("feedforward command", command, "Hz",
                                   max_size=MAX_COMMAND_SAMPLES)
        self.dt = check_number("dt", dt, "s", low=0, low_open=True)
        self._k = 0

    def reset(self) -> None:
        """Start the playback again."""
        self._k = 0

    def step(self, t: float, measurement: Measurement) -> float:
        """The next command sample (0 Hz after the end)."""
        k = self._k
        self._k += 1
        return float(self.command[k]) if k < len(self.command) else 0.0

    def stats(self) -> dict[str, Any]:
        """Nothing to report for an open-loop playback."""
        return {"samples": len(self.command)}


class PlantResponse(NamedTuple):
    """What the nonlinear plant does under a command played open loop from rest, at the start of
    each sample (:func:`simulated_response`), without sensor noise."""

    slider_pos: NDArray[np.float64]
    """Slider position, m."""
    tip: NDArray[np.float64]
    """Tip deflection relative to the slider, m."""
    strain: NDArray[np.float64]
    """Root strain, -."""
    states: NDArray[np.float64]
    """The plant's (mechanical) state, one column per sample."""


def simulated_response(plant: CoupledModel, command: NDArray[np.float64], dt: float
                       ) -> PlantResponse:
    """The slider position, tip deflection and root strain of the nonlinear model ``plant`` at
    the start of each sample of ``command`` (Hz, one per ``dt`` s, played open loop from rest; on
    the ``dq`` law the machine magnetised first), without sensor noise: what a feedback
    controller's filter should expect along its plan.

    It steps the plant's own integrator over the whole command at once, as the closed loop steps
    it (in the compiled loop where the process has loaded it, ``load_compiled_loop``: 1 ms for the
    seed's plan against 60 ms in Python)."""
    samples = len(command)
    substeps = steps_per_sample(dt)
    h = dt / substeps
    integrator = FixedStepIntegrator(plant, h, steps=len(command) * substeps)
    drive = plant.design.drive
    held = np.repeat(np.clip(np.asarray(command, dtype=float), -drive.max_frequency,
                             drive.max_frequency), substeps)
    states = np.zeros((plant.n_states, len(held) + 1))
    integrator.advance(np.zeros(plant.n_states), held, 0.0, np.zeros(len(held)), states,
                       np.empty(len(held) + 1), 0, max_rate_step=drive.max_frequency_rate * h,
                       torques=np.zeros(len(held) + 1))
    c = plant.output_matrices()[0]
    sampled = states[:, :samples * substeps:substeps]
    return PlantResponse(slider_pos=c[0] @ sampled, tip=c[3] @ sampled, strain=c[4] @ sampled,
                         states=sampled)


def simulated_strain(plant: CoupledModel, command: NDArray[np.float64], dt: float
                     ) -> NDArray[np.float64]:
    """The root strain of the nonlinear model ``plant`` at the start of each sample of ``command``
    (Hz, one per ``dt`` s, played open loop from rest), without sensor noise: what a feedback
    controller's filter should expect of the gauge along its plan (:func:`simulated_response`).

    The linear zero-order-hold model a reference is predicted on leaves out what the drive does
    within a sample (it slews to each command at its rate limit, with the motor's lag behind it),
    the torque curve and the modes past the design model's. On a strongly excited arm that is a
    per cent or more of the strain's peak, many settling tolerances of tip deflection, and a filter
    that takes it for a deviation steers the move off its plan (docs/controllers.md, "The
    reference's strain")."""
    return simulated_response(plant, command, dt).strain
