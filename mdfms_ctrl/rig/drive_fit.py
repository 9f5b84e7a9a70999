"""The drive's stage of the identification: the command to the measured slider position, on the
nonlinear plant with the identified arm (the friction, the shaft's inertia and the torque curve's
slope set how the slider lags the drive's synchronous speed)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from ..errors import ParameterError, SolverError
from ..model.parameters import Design
from ..model.plant import build_model
from ..model.simulate import slewed_step
from .information import NOT_SEPARABLE
from .records import Record
from .response import PLANT_MODES, autocorrelation_time, quantum
from .result import IdentificationResult

__all__ = ["DRIVE_KEYS", "VAGUE_DRIVE", "fit_drive"]

DRIVE_KEYS = ("slider.friction", "motor.rotor_inertia", "motor.overload_factor")
"""The drive's parameters ``--free`` can add: fitted from the command to the measured slider motion
(the friction torque, the shaft's inertia and the torque curve's slope set how the slider lags the
drive's synchronous speed). On the seed rig the friction's slip moves the slider by less than an
encoder count, and the inertia and the overload factor act through their ratio: the fit says so
(``held``, ``not_separable``)."""

VAGUE_DRIVE = 0.5
"""Relative 95 % half-width beyond which a drive parameter is held at the design's value."""

MAX_EVALUATIONS = 30
"""Simulations the drive's fit may take (each one is the nonlinear plant over every record)."""

BARRIER = 1e3
"""The residual of a trial point where the plant cannot be simulated (the fit steps back)."""


def _applied_frequency(record: Record, design: Design) -> NDArray:
    """The supply frequency the drive applies for the recorded command (range, then rate) as
    each sample interval's mean, as :func:`~mdfms_ctrl.model.closed_loop.run_closed_loop`'s integrator
    applies it: the drive slews linearly at its rate limit towards the command, reaching it in
    ``|d| / (rate dt)`` of the interval on a step ``d`` (mean ``command - d |d| / (2 rate dt)``),
    or slews the whole interval (mean half-way)."""
    limit, step = design.drive.max_frequency, design.drive.max_frequency_rate * record.dt
    command = np.clip(record.supply_freq, -limit, limit)
    applied = np.empty(len(command))
    value = 0.0
    for k in range(len(command) - 1):
        value, applied[k] = slewed_step(value, float(command[k + 1]), step)
    applied[-1] = value
    return applied


class _DriveProblem:
    def __init__(self, design: Design, records: list[Record], keys: list[str]) -> None:
        self.design, self.records, self.keys = design, records, keys
        self.applied = [_applied_frequency(r, design) for r in records]
        self.scale = [max(quantum(r.slider_pos) / math.sqrt(12), 1e-9) for r in records]
        self.start = np.array([math.log(_value(design, k)) for k in keys])

    def design_at(self, theta: NDArray) -> Design:
        return self.design.replace(**{k: float(math.exp(t)) for k, t in
                                      zip(self.keys, theta, strict=True)})

    def positions(self, theta: NDArray) -> list[NDArray]:
        from ..model.simulate import simulate

        model = build_model(self.design_at(theta), modes=PLANT_MODES, coupling="two-way",
                            torque_law="kloss")
        return [simulate(model, r.t - r.t[0], f).outputs[0] for r, f in
                zip(self.records, self.applied, strict=True)]

    def residuals(self, theta: NDArray, *, strict: bool = False) -> NDArray:
        """The normalised position residuals at ``theta``; where the plant cannot be simulated
        there, a large constant (a barrier for the fit's trial steps) or, ``strict``, a
        :class:`~mdfms_ctrl.errors.SolverError` naming the values."""
        try:
            simulated = self.positions(theta)
        except (ParameterError, SolverError, np.linalg.LinAlgError, ValueError) as exc:
            if strict:
                values = ", ".join(f"{k} = {math.exp(v):.4g}"
                                   for k, v in zip(self.keys, theta, strict=True))
                raise SolverError(f"the drive's simulation failed at {values} ({exc})") from None
            return np.full(sum(len(r.t) for r in self.records), BARRIER)
        return np.concatenate([(y - r.slider_pos) / scale for y, r, scale in
                               zip(simulated, self.records, self.scale, strict=True)])


def _value(design: Design, key: str) -> float:
    section, name = key.split(".")
    return float(getattr(getattr(design, section), name))


def fit_drive(result: IdentificationResult, records: list[Record], keys: list[str]
              ) -> IdentificationResult:
    """``result`` (the arm identified) with the drive's ``keys`` (:data:`DRIVE_KEYS`) fitted to
    the command and the measured slider position, on the nonlinear plant of its design.

    The keys are screened first with the Jacobian at the design's values: a key the records cannot
    tell even with white residuals (95 % half-width over :data:`VAGUE_DRIVE`) is held, and of two
    keys whose columns correlate over :data:`~mdfms_ctrl.rig.information.NOT_SEPARABLE` the weaker
    is held (the pair is reported not separable): an unidentifiable parameter would only stall the
    fit. A simulation that fails at the design's values is a :class:`~mdfms_ctrl.errors.SolverError`
    (not a flat residual the screening would read as "the records do not tell it")."""
    held = dict(result.held)
    not_separable = list(result.not_separable)
    problem = _DriveProblem(result.design, records, list(keys))
    jac = _drive_jacobian(problem, problem.start)
    norms = np.sqrt(np.sum(jac**2, axis=0))
    kept = []
    for i, key in enumerate(problem.keys):
        width = 1.96 / max(norms[i], 1e-300)
        if width > VAGUE_DRIVE:
            held[key] = (f"the records do not tell it (+/-{100 * width:.0f} % at 95 % even with "
                         "white residuals): held at the design's value")
        else:
            kept.append(i)
    for a in list(kept):
        for b in list(kept):
            if a < b and a in kept and b in kept:
                corr = float(jac[:, a] @ jac[:, b] / (norms[a] * norms[b]))
                if abs(corr) > NOT_SEPARABLE:
                    weak = a if norms[a] < norms[b] else b
                    kept.remove(weak)
                    other = b if weak == a else a
                    not_separable.append(
                        f"{problem.keys[a]} and {problem.keys[b]} are not separable by these "
                        f"records (correlation {corr:+.3f})")
                    held[problem.keys[weak]] = (f"not separable from {problem.keys[other]}: held "
                                                "at the design's value")
    estimates, intervals = dict(result.estimates), dict(result.intervals)
    errors = dict(result.standard_errors)
    base = design = result.design
    rows = list(result.fit)
    if kept:
        problem = _DriveProblem(base, records, [problem.keys[i] for i in kept])
        fit = optimize.least_squares(problem.residuals, problem.start, method="trf",
                                     diff_step=1e-2, max_nfev=MAX_EVALUATIONS)
        if fit.status <= 0 or np.any(fit.fun == BARRIER):
            raise SolverError(f"the drive's fit did not converge in {fit.nfev} evaluations "
                              f"({fit.message})")
        # the encoder's steps are an error in the measured position that least squares does not
        # see as noise: refit on the position quantised once more, and count the shift
        rng = np.random.default_rng(2)
        requantised = _DriveProblem(base, [dataclasses.replace(
            r, slider_pos=r.slider_pos + quantum(r.slider_pos) * rng.uniform(
                -0.5, 0.5, len(r.t))) for r in records], problem.keys)
        shifted = optimize.least_squares(requantised.residuals, fit.x, method="trf",
                                         diff_step=1e-2, max_nfev=15)
        sd = np.sqrt(_drive_errors(problem, fit) ** 2 + (shifted.x - fit.x) ** 2)
        for i, key in enumerate(problem.keys):
            value = float(math.exp(fit.x[i]))
            estimates[key] = value
            intervals[key] = (float(math.exp(fit.x[i] - 1.96 * sd[i])),
                              float(math.exp(fit.x[i] + 1.96 * sd[i])))
            errors[key] = (float(sd[i] * value), math.nan)
            design = design.replace(**{key: value})
        theta = fit.x
    else:
        theta = problem.start
    for record, y in zip(records, problem.positions(theta), strict=True):
        residual = y - record.slider_pos
        spread = float(np.std(record.slider_pos))
        rows.append({"record": record.source, "channel": "slider_pos",
                     "nrmse": float(np.sqrt(np.mean(residual**2))) / spread,
                     "vaf_pct": 100 * (1 - float(np.var(residual)) / spread**2)})
    return dataclasses.replace(result, design=design, estimates=estimates, intervals=intervals,
                               standard_errors=errors, held=held, fit=rows,
                               not_separable=not_separable)


def _drive_jacobian(problem: _DriveProblem, theta: NDArray, step: float = 0.02) -> NDArray:
    """Forward differences of the normalised position residual in the log-parameters."""
    base = problem.residuals(theta, strict=True)
    columns = []
    for i in range(len(theta)):
        shifted = theta.copy()
        shifted[i] += step
        columns.append((problem.residuals(shifted, strict=True) - base) / step)
    return np.column_stack(columns)


def _drive_errors(problem: _DriveProblem, fit: optimize.OptimizeResult) -> NDArray:
    """Standard errors of the drive's log-parameters: the sandwich covariance with the position
    residual's autocorrelation time (the residual of a position is smooth: few independent
    samples)."""
    r, jac = fit.fun, fit.jac
    a = jac.T @ jac
    tau = autocorrelation_time(r, max_lag=round(1.0 / problem.records[0].dt))
    variance = float(r @ r) / max(1, len(r) - len(fit.x))
    covariance = np.linalg.pinv(a) * variance * tau
    return np.sqrt(np.maximum(np.diag(covariance), 0.0))
