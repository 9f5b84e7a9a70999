"""Multiple-model adaptive MPC: a bank of plans and MPCs, and a supervisor that picks one.

One MPC on the nominal model settles the nominal move at the minimum time, but on an arm whose first
mode is 30 % low it takes 3.2 s (docs/notes, note 6): the minimum-time plan is made for
one arm, and a softer arm deflects twice as far under the same deceleration and is left ringing.
The bank holds, for each of several first-mode frequency errors ``e_i``, the minimum-time plan of
the arm with that error and an MPC with its own Kalman filter on that model
(:class:`~mdfms_ctrl.control.mpc.MPCController`). The loop starts with the nominal member.

The supervisor identifies the arm from the start of the move. Each member's reference model
(``reference_modes`` modes) predicts the root strain under the command actually applied, open
loop, as a deviation from its own plan's prediction::

    x_i+ = A_i x_i + B_i (u - u_ff,i),   e_i = strain - strain_ref,i - c_i x_i,
    J_i  = sum e_i^2 / strain_scale^2

(an output-error fit: unlike a Kalman filter's innovation, the error of a wrong model grows instead
of being corrected away). The loop passes to the best member ``b`` once ``(J_active - J_b) / 2 >
threshold`` (a likelihood-ratio test with Gaussian errors of ``strain_scale``). Switching is allowed
only during the first ``window`` seconds; afterwards the model is kept (identify, then commit).
Every member's filter runs during the window, with the applied command, so a member taking over
starts from a current estimate of its own deviation; after it, only the active member runs.

Measured on the seed move (docs/notes, note 8): the start of the move identifies the
nearest member within 10-75 ms; a switch later in the move (when two members fit about equally)
disturbed the move more than the mismatch it fixed, hence the window.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from ..model.closed_loop import Measurement
from .mpc import SOFT_KINDS, MPCController

__all__ = ["AdaptiveMPC", "SupervisorSettings"]


@dataclass(frozen=True)
class SupervisorSettings:
    """How the supervisor identifies the arm (docs/notes, note 8).

    Attributes
    ----------
    window
        Seconds from the start during which the loop may pass to another member.
    threshold
        Log-likelihood margin a member needs over the active one to take over.
    strain_scale
        Strain error counted as one standard deviation of the output error.
    """

    window: float = 0.1
    threshold: float = 5.0
    strain_scale: float = 1e-6

    def __post_init__(self) -> None:
        for name in ("window", "threshold"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                raise ParameterError(f"supervisor {name} = {value} must be finite and >= 0")
        if not (self.strain_scale > 0 and math.isfinite(self.strain_scale)):
            raise ParameterError(f"strain_scale = {self.strain_scale} must be finite and > 0")


class AdaptiveMPC:
    """A bank of MPCs on models with scaled first modes, run by an output-error supervisor.

    Parameters
    ----------
    members
        The MPCs, one per model, all at the same sample time, each with its own plan.
    frequency_errors
        The first-mode frequency error of each member's model (``0`` for the nominal one, which
        the loop starts with).
    predictors
        Each member's reference model (ZOH-discrete at the same sample time, input
        ``supply_freq``, output ``root_strain``), which predicts its plan.
    settings
        Identification window, threshold and strain scale.
    """

    def __init__(self, members: Sequence[MPCController], frequency_errors: Sequence[float],
                 predictors: Sequence[ct.StateSpace],
                 settings: SupervisorSettings | None = None) -> None:
        if not members or not len(members) == len(frequency_errors) == len(predictors):
            raise ParameterError("the bank needs members, and one frequency error and one "
                                 "predictor per member")
        errors = [float(e) for e in frequency_errors]
        if 0.0 not in errors:
            raise ParameterError("the bank must hold the nominal model (frequency error 0)")
        dts = {m.dt for m in members} | {float(p.dt) for p in predictors}
        if len(dts) != 1:
            raise ParameterError(f"the bank's models have different sample times {sorted(dts)} s")
        self.members = list(members)
        self.frequency_errors = errors
        self.settings = settings or SupervisorSettings()
        self.dt = members[0].dt
        self.nominal_index = errors.index(0.0)
        """The member the bank starts with (the nominal model's)."""
        self._window = round(self.settings.window / self.dt)
        self._a = [p.A for p in predictors]
        self._b = [p.B[:, 0] for p in predictors]
        self._c = [p.C[p.output_labels.index("root_strain")] for p in predictors]
        self.reset()

    def predictor(self, i: int) -> tuple[NDArray, NDArray, NDArray]:
        """Member ``i``'s strain predictor ``(a, b, c)``: ``x+ = a x + b du``, the strain's
        deviation ``c x`` the supervisor compares with the gauge's."""
        return self._a[i], self._b[i], self._c[i]

    def reset(self) -> None:
        """Every member back to the start, the nominal one active, the evidence at zero."""
        for member in self.members:
            member.reset()
        self.active = self.nominal_index
        self.evidence = np.zeros(len(self.members))
        self._x = [np.zeros(len(b)) for b in self._b]
        self._k = 0
        self.switches: list[tuple[float, float]] = []
        self.solve_times: list[float] = []
        self.rejected_samples = 0

    @property
    def active_error(self) -> float:
        """Frequency error of the model in charge."""
        return self.frequency_errors[self.active]

    def step(self, t: float, measurement: Measurement) -> float:
        """One sample: identify (during the window), the active member's QP, the predictions."""
        started = time.perf_counter()
        if not (math.isfinite(measurement.slider_pos) and math.isfinite(measurement.root_strain)):
            self.rejected_samples += 1  # every member's filter predicts through it, too
        if self._k >= self._window:
            u = self.members[self.active].step(t, measurement)
        else:
            u = self._identifying_step(t, measurement)
        self._k += 1
        self.solve_times.append(time.perf_counter() - started)
        return u

    def _identifying_step(self, t: float, measurement: Measurement) -> float:
        scale = self.settings.strain_scale
        strain = measurement.root_strain
        for i, member in enumerate(self.members):
            if not math.isfinite(strain):  # no evidence from a faulty sample
                break
            ref = member.reference.measured
            predicted = ref[1, min(self._k, ref.shape[1] - 1)] + float(self._c[i] @ self._x[i])
            self.evidence[i] += ((strain - predicted) / scale) ** 2
        best = int(np.argmin(self.evidence))
        margin = 0.5 * (self.evidence[self.active] - self.evidence[best])
        if best != self.active and margin > self.settings.threshold:
            self.active = best
            self.switches.append((float(t), self.frequency_errors[best]))
        posts = [member.estimate(measurement) for member in self.members]
        u = self.members[self.active].command(posts[self.active])
        for i, (member, x_post) in enumerate(zip(self.members, posts, strict=True)):
            applied = member.advance(x_post, u)  # u itself, or the command in flight that
            du = applied - member.feedforward(self._k)  # reaches the drive now
            self._x[i] = self._a[i] @ self._x[i] + self._b[i] * du
        return u

    def stats(self) -> dict[str, Any]:
        """Step-time percentiles, the switches, and the members' solver counts added up."""
        times = np.array(self.solve_times) if self.solve_times else np.zeros(1)
        iterations = [i for m in self.members for i in m.iterations]
        slack = np.max([m.max_slack for m in self.members], axis=0)
        return {
            "step_time_median_s": float(np.median(times)),
            "step_time_p99_s": float(np.percentile(times, 99)),
            "iterations_median": float(np.median(iterations)) if iterations else 0.0,
            "fallbacks": sum(m.fallbacks for m in self.members),
            "inaccurate_solves": sum(m.inaccurate for m in self.members),
            "rejected_samples": self.rejected_samples,
            "solver_outcomes": _added([m.outcomes for m in self.members]),
            "max_relative_violation": dict(zip(SOFT_KINDS, slack.tolist(), strict=True)),
            "model_bank": list(self.frequency_errors),
            "identified_frequency_error": self.active_error,
            "switches": [{"t_s": t, "frequency_error": e} for t, e in self.switches],
        }


def _added(counts: Sequence[dict[str, int]]) -> dict[str, int]:
    """Counters of several members added up, by key."""
    total: dict[str, int] = {}
    for count in counts:
        for key, value in count.items():
            total[key] = total.get(key, 0) + value
    return dict(sorted(total.items()))
