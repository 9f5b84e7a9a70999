"""Grey-box identification of the arm's physical parameters from a rig's records.

docs/identification.md has the derivation, the test, the accuracy measured and how to use it on a
rig. The fitted model is the coupled plant of :func:`~mdfms_ctrl.model.plant.build_model` (the two-way
Lagrangian of docs/model.md, section 4, with the plant's 6 modes) driven by the slider motion the
encoder measured. The arm's rows of the two-way equations are, with ``y = r phi``::

    eta_i'' + 2 zeta_i w_i eta_i' + w_i^2 eta_i = -g_i y''
    root_strain = k sum_i s_i eta_i,          tip_accel = y'' + sum_i t_i eta_i''

(``w_i``, ``g_i``, ``s_i``, ``t_i``: the model's arm frequencies, modal coupling, strain and tip
gains; ``k`` the strain gauge's gain and sign). The motor, the drive and the friction act on the arm
only through ``y``, which the encoder measures: so the strain and the accelerometer are exact linear
responses to the measured slider motion, whatever the torque law, and the fit needs no model of the
drive. Per mode, ``eta_i = -g_i s^2 / (s^2 + 2 zeta_i w_i s + w_i^2) y`` is a proper filter of the
sampled position (first-order hold); the accelerometer is compared through a second-order low-pass
``L(s)`` applied to both sides (a state-variable filter: ``L s^2`` makes the model proper).

The fit is an output-error least-squares problem (``scipy.optimize.least_squares``) in the free
parameters (default: Young's modulus, the tip mass, the damping of the lowest modes, the gauge's
gain), every channel weighted by its residual's standard deviation, started from the best point of a
grid over the first-mode frequency and the tip mass (output-error costs have a local minimum per
resonance). The 95 % intervals come from the Jacobian at the optimum, the residuals' variance and
their integrated autocorrelation time (colored residuals carry less information), checked against a
moving-block residual bootstrap; the wider of the two is reported. A pair whose correlation exceeds
:data:`NOT_SEPARABLE` is reported as not separable; if it is Young's modulus and the tip mass, the
tip mass is held at the design's value and the rest fitted again (the product, the first mode's
frequency, is what the data tell).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import optimize, signal

from ..errors import ParameterError, SolverError
from ..model.parameters import Design
from ..model.plant import CoupledModel, build_model, coupled_modes
from .drive_fit import DRIVE_KEYS, fit_drive
from .information import (
    MIN_SNR,
    MIN_START_VAF,
    NOT_SEPARABLE,
    RESIDUAL_NOISE_RATIO,
    RecordInformation,
    explained_variance,
    fisher_information,
    record_information,
    refuse_uninformative,
)
from .records import Record, first_mode_period_check
from .response import (
    PLANT_MODES,
    Channels,
    ModeResponses,
    autocorrelation_time,
    measured_channels,
    predict,
    prepare,
    quantum,
)
from .result import IdentificationResult

__all__ = ["DEFAULT_FREE", "DRIVE_KEYS", "FREE_KEYS", "IdentificationResult", "identify"]

GAUGE = "gauge.strain_gain"
"""The strain gauge's gain and sign: identified, but a property of the sensor, not of the design."""

FREE_KEYS = ("arm.youngs_modulus", "arm.tip_mass", "model.mode_damping[0]",
             "model.mode_damping[1]", "model.mode_damping[2]", GAUGE)
"""The parameters the identification can fit (``--free``)."""

DEFAULT_FREE = ("arm.youngs_modulus", "arm.tip_mass", "model.mode_damping[0]",
                "model.mode_damping[1]", "model.mode_damping[2]", GAUGE)
"""The default free parameters: the two that set the modes, the lowest three modes' damping (those
the records cannot tell are held, :data:`VAGUE_DAMPING`), the gauge (dropped when no record has a
strain channel)."""

VAGUE = 0.05
"""Relative 95 % half-width beyond which a correlated estimate counts as not determined."""

VAGUE_DAMPING = 0.5
"""Relative 95 % half-width beyond which a damping ratio of the second or a higher mode is held at
the design's value (the records do not tell it)."""

SYSTEMATIC = {"arm.youngs_modulus": 3e-4, "arm.tip_mass": 5e-3, "model.mode_damping[0]": 4e-3,
              "model.mode_damping[1]": 4e-3, "model.mode_damping[2]": 8e-3, GAUGE: 3.5e-3}
"""The method's own error, a relative standard uncertainty added to each estimate's (a Type-B
term): the largest bias measured on eight simulated rigs whose gauges had no noise (first-mode
errors -30..+30 %, tip masses 0.02-0.15 kg, damping 0.5-3 %; the encoder's quantisation and the
drive's 5 ms steps between samples remain), rounded up (docs/identification.md, section 4). The
rigs of tests/test_identification.py are others."""

BOOTSTRAP_SAMPLES = 10
"""Refits of the moving-block residual bootstrap that checks the Jacobian's intervals."""

MAX_EVALUATIONS = 400
"""Residual evaluations the fit may take before it counts as not converged."""

REFIT_EVALUATIONS = 60
"""Residual evaluations of each refit of the intervals (the bootstrap's and the model-form
variants', from the optimum): one that stops at the limit is counted in the result's warnings."""

BARRIER = 1e3
"""The residual of a trial point where the model cannot be evaluated (the fit steps back from it;
a fit that ends there is a :class:`~mdfms_ctrl.errors.SolverError`)."""


# --------------------------------------------------------------------------------------------
# The parameters.
# --------------------------------------------------------------------------------------------


def _design_with(design: Design, values: dict[str, float]) -> Design:
    """The design with identified values (the gauge left out, damping as per-mode entries)."""
    changes: dict[str, Any] = {}
    damping = list(design.model.damping(3))
    mode_keys = False
    for key, value in values.items():
        if key.startswith("model.mode_damping["):
            damping[int(key[len("model.mode_damping["):-1])] = value
            mode_keys = True
        elif key != GAUGE:
            changes[key] = value
    if mode_keys:
        # the modes past the highest identified one take its damping (closer to the rig than the
        # design's value: their quasi-static and resonant tails reach into the fitted band)
        last = max(int(k[len("model.mode_damping["):-1]) for k in values
                   if k.startswith("model.mode_damping["))
        changes["model.mode_damping"] = [damping[min(i, last)] for i in range(PLANT_MODES)]
    return design.replace(**changes) if changes else design


class _Parameters:
    """Free parameters: their transforms (logarithms for the positive ones), bounds and names."""

    def __init__(self, design: Design, free: Sequence[str]) -> None:
        self.keys = list(free)
        self.design = design
        mass_cap = 20 * design.arm.mass
        self._spec = []
        for key in self.keys:
            if key == "arm.youngs_modulus":
                self._spec.append(("log", design.arm.youngs_modulus, 1e8, 1e13))
            elif key == "arm.tip_mass":
                self._spec.append(("lin", design.arm.tip_mass, 0.0, mass_cap))
            elif key.startswith("model.mode_damping["):
                i = int(key[len("model.mode_damping["):-1])
                self._spec.append(("log", design.model.damping(i + 1)[i], 1e-4, 0.5))
            elif key == GAUGE:
                self._spec.append(("lin", 1.0, -10.0, 10.0))

    @property
    def kinds(self) -> list[str]:
        """``"log"`` or ``"lin"``: how each parameter is fitted."""
        return [kind for kind, *_rest in self._spec]

    def to_theta(self, values: dict[str, float]) -> NDArray:
        out = []
        for key, (kind, *_rest) in zip(self.keys, self._spec, strict=True):
            v = values[key]
            out.append(math.log(v) if kind == "log" else v)
        return np.array(out)

    def to_values(self, theta: NDArray) -> dict[str, float]:
        return {key: float(math.exp(t) if kind == "log" else t)
                for key, (kind, *_rest), t in zip(self.keys, self._spec, theta, strict=True)}

    def bounds(self) -> tuple[NDArray, NDArray]:
        low, high = [], []
        for kind, _v, lo, hi in self._spec:
            low.append(math.log(lo) if kind == "log" else lo)
            high.append(math.log(hi) if kind == "log" else hi)
        return np.array(low), np.array(high)

    def initial(self) -> dict[str, float]:
        return {key: v for key, (_k, v, _lo, _hi) in zip(self.keys, self._spec, strict=True)}

    def jacobian_to_values(self, theta: NDArray) -> NDArray:
        """d value / d theta, per parameter (diagonal)."""
        return np.array([math.exp(t) if kind == "log" else 1.0
                         for (kind, *_rest), t in zip(self._spec, theta, strict=True)])


# --------------------------------------------------------------------------------------------
# The fit.
# --------------------------------------------------------------------------------------------


class _Problem:
    def __init__(self, design: Design, channels: list[Channels], params: _Parameters) -> None:
        self.design, self.channels, self.params = design, channels, params
        self.fixed_gauge = 1.0
        self.unconverged_refits = 0
        self.responses = ModeResponses()
        self._arms: dict[tuple[float, float], CoupledModel] = {}
        self.scale: dict[tuple[int, str], float] = {}
        for i, ch in enumerate(channels):
            for name, values in measured_channels(ch).items():
                self.scale[(i, name)] = float(np.std(values)) or 1.0

    def model(self, values: dict[str, float]) -> CoupledModel:
        """The coupled model at ``values``; the arm's matrices depend on Young's modulus and the
        tip mass only, so a change of damping reuses them (cached)."""
        design = _design_with(self.design, values)
        key = (design.arm.youngs_modulus, design.arm.tip_mass)
        arm = self._arms.get(key)
        if arm is None:
            if len(self._arms) > 64:
                self._arms.clear()
            arm = self._arms[key] = build_model(design, modes=PLANT_MODES, coupling="two-way")
        return dataclasses.replace(arm, design=design)

    def predictions(self, values: dict[str, float]) -> list[dict[str, NDArray]]:
        model = self.model(values)
        gauge = values.get(GAUGE, self.fixed_gauge)
        return [predict(model, ch, gauge, self.responses, i)
                for i, ch in enumerate(self.channels)]

    def residuals(self, theta: NDArray) -> NDArray:
        values = self.params.to_values(theta)
        try:
            predictions = self.predictions(values)
        except (ParameterError, np.linalg.LinAlgError, ValueError):
            return np.full(self.size, BARRIER)
        parts = []
        for i, (ch, pred) in enumerate(zip(self.channels, predictions, strict=True)):
            for name, measured in measured_channels(ch).items():
                parts.append((pred[name] - measured) / self.scale[(i, name)])
        r = np.concatenate(parts)
        return r if np.all(np.isfinite(r)) else np.full(self.size, BARRIER)

    @property
    def size(self) -> int:
        return sum(len(v) for ch in self.channels for v in measured_channels(ch).values())


def _grid_start(problem: _Problem, params: _Parameters, cutoff_hz: float) -> dict[str, float]:
    """The best (first-mode frequency factor, tip mass) of a grid, the gauge solved linearly; the
    costs are evaluated on the channels decimated to 2.4 times the low-pass cutoff (they are
    low-passed already: a quarter of the work at 1 kHz, the same grid point chosen)."""
    steps = [max(1, math.floor(1.0 / (ch.dt * 2.4 * cutoff_hz))) for ch in problem.channels]
    if max(steps) > 1:  # each record to its own rate (records may be sampled differently)
        coarse_problem = _Problem(problem.design, [ch.decimated(step) for ch, step in
                                                   zip(problem.channels, steps, strict=True)],
                                  params)
        coarse_problem.fixed_gauge = problem.fixed_gauge
        problem = coarse_problem
    design = problem.design
    start = params.initial()
    free_mass = "arm.tip_mass" in params.keys
    masses = (np.unique(np.concatenate([[design.arm.tip_mass], np.linspace(
        0.0, min(4 * max(design.arm.tip_mass, 0.05), 20 * design.arm.mass), 5)]))
        if free_mass else [design.arm.tip_mass])
    coarse = [(m, f) for m in masses for f in np.exp(np.linspace(math.log(0.55), math.log(1.6),
                                                                 33))]
    best = _grid_best(problem, params, start, coarse)
    factor = math.sqrt(best["arm.youngs_modulus"] / design.arm.youngs_modulus) if (
        "arm.youngs_modulus" in best) else 1.0
    mass = best.get("arm.tip_mass", design.arm.tip_mass)
    fine = [(m, factor * r) for m in ([mass] if not free_mass else
                                      np.unique(np.clip([mass * 0.7, mass, mass * 1.3 + 0.005],
                                                        0.0, 20 * design.arm.mass)))
            for r in np.exp(np.linspace(-0.025, 0.025, 11))]
    return _grid_best(problem, params, start, fine)


def _grid_best(problem: _Problem, params: _Parameters, start: dict[str, float],
               grid: list[tuple[float, float]]) -> dict[str, float]:
    """The best ``(tip mass, frequency factor)`` of ``grid``, the gauge solved linearly."""
    design = problem.design
    if "arm.youngs_modulus" not in params.keys:
        grid = list({(m, 1.0) for m, _f in grid})
    best, best_cost = dict(start), math.inf
    for mass, factor in grid:
        values = dict(start)
        if "arm.youngs_modulus" in params.keys:
            values["arm.youngs_modulus"] = design.arm.youngs_modulus * factor**2
        if "arm.tip_mass" in params.keys:
            values["arm.tip_mass"] = float(mass)
        try:
            predictions = problem.predictions({**values, GAUGE: 1.0})
        except ParameterError:
            continue
        gauge = problem.fixed_gauge
        if GAUGE in params.keys:
            num = den = 0.0
            for i, (ch, pred) in enumerate(zip(problem.channels, predictions, strict=True)):
                if ch.strain is not None:
                    weight = problem.scale[(i, "root_strain")] ** -2
                    num += weight * float(pred["root_strain"] @ ch.strain)
                    den += weight * float(pred["root_strain"] @ pred["root_strain"])
            gauge = float(np.clip(num / den, -9.9, 9.9)) if den > 0 else 1.0
        cost = 0.0
        for i, (ch, pred) in enumerate(zip(problem.channels, predictions, strict=True)):
            for name, measured in measured_channels(ch).items():
                model = gauge * pred[name] if name == "root_strain" else pred[name]
                cost += float(np.sum((model - measured) ** 2)) / problem.scale[(i, name)] ** 2
        if cost < best_cost:
            best_cost, best = cost, {**values, GAUGE: gauge}
    return {k: best[k] for k in params.keys}


def _fit(problem: _Problem, start: dict[str, float]) -> optimize.OptimizeResult:
    params = problem.params
    low, high = params.bounds()
    theta0 = np.clip(params.to_theta(start), low + 1e-9, high - 1e-9)
    result = optimize.least_squares(problem.residuals, theta0, bounds=(low, high),
                                    x_scale="jac", method="trf", xtol=1e-10, ftol=1e-10,
                                    max_nfev=MAX_EVALUATIONS)
    if result.status <= 0 or not np.all(np.isfinite(result.x)):
        raise SolverError(f"the identification's least-squares fit did not converge in "
                          f"{result.nfev} evaluations ({result.message})")
    values = params.to_values(result.x)
    if np.any(result.fun == BARRIER):
        where = ", ".join(f"{k} = {v:.4g}" for k, v in values.items())
        raise SolverError(f"the identification's fit ended where the model cannot be evaluated "
                          f"({where})")
    at_bound = [key for key, x, lo, hi in zip(params.keys, result.x, low, high, strict=True)
                if min(x - lo, hi - x) <= 1e-6 * max(1.0, abs(hi - lo))]
    if at_bound:
        raise ParameterError(
            "the fit ended at the bound of " + ", ".join(f"{k} ({values[k]:.4g})" for k in at_bound)
            + ": the records are not of this design's arm (another rig, or a design far from it)")
    return result


def _check_start_explains(problem: _Problem, start: dict[str, float]) -> None:
    """Refuse records whose strain the best arm of the first search does not explain
    (:data:`~mdfms_ctrl.rig.information.MIN_START_VAF`): noise, or another rig's record."""
    for ch, pred in zip(problem.channels, problem.predictions(start), strict=True):
        if ch.strain is None:
            continue
        vaf = explained_variance(ch.strain, pred["root_strain"])
        if vaf < MIN_START_VAF:
            raise ParameterError(
                f"{ch.record.source}: the strain does not follow the slider's motion on any arm "
                f"this design can be calibrated to (the best explains {max(vaf, 0.0):.0f} % of "
                f"its variance, at least {MIN_START_VAF:g} % needed): a record of noise, or of "
                "another rig")


def _jacobian(problem: _Problem, theta: NDArray, step: float = 1e-6) -> NDArray:
    """Forward differences of the weighted residuals in the fitted coordinates."""
    base = problem.residuals(theta)
    columns = []
    for i in range(len(theta)):
        shifted = np.array(theta, dtype=float)
        shifted[i] += step * max(1.0, abs(shifted[i]))
        columns.append((problem.residuals(shifted) - base) / (shifted[i] - theta[i]))
    return np.column_stack(columns)


def _reweight(problem: _Problem, values: dict[str, float]) -> None:
    """Weight each channel by its residual's standard deviation at ``values``."""
    for i, (ch, pred) in enumerate(zip(problem.channels, problem.predictions(values),
                                       strict=True)):
        for name, measured in measured_channels(ch).items():
            rms = float(np.std(pred[name] - measured))
            if rms > 0:
                problem.scale[(i, name)] = rms


def identify(records: Record | Sequence[Record], design: Design, *,
             free: Sequence[str] | None = None, bootstrap: int = BOOTSTRAP_SAMPLES,
             seed: int = 0) -> IdentificationResult:
    """Fit the design's free parameters to one or more records (module docstring).

    The arm's parameters are fitted first (from the measured slider motion to the strain and the
    accelerometer); the drive's (:data:`DRIVE_KEYS`, when asked for) then from the command to the
    measured slider motion, on the nonlinear plant with the identified arm.

    Parameters
    ----------
    records
        The records (:func:`~mdfms_ctrl.rig.records.read_record`); each is fitted from rest.
    design
        The design to calibrate: its geometry, densities and drive are taken as known.
    free
        Keys of :data:`FREE_KEYS` to fit (default :data:`DEFAULT_FREE`).
    bootstrap
        Refits of the residual bootstrap that checks the intervals (0: none).
    seed
        Seed of the bootstrap's resampling.

    Raises
    ------
    ParameterError
        On an unknown free key, a record shorter than one first-mode period, a gauge asked for
        without any strain channel, or a record that tells nothing about the arm
        (:mod:`~mdfms_ctrl.rig.information`: the slider did not move, the strain is constant, of a
        level the gauge cannot explain, noise, or another rig's), or a fit that ends at a bound.
    SolverError
        When a fit does not converge.
    """
    records = [records] if isinstance(records, Record) else list(records)
    if not records:
        raise ParameterError("identify needs at least one record")
    if not isinstance(design, Design):
        raise ParameterError("identify needs a Design (load one with load_design)")
    free = list(DEFAULT_FREE if free is None else free)
    for key in free:
        if key not in FREE_KEYS + DRIVE_KEYS:
            raise ParameterError(f"--free {key} cannot be identified here; identifiable keys: "
                                 + ", ".join(FREE_KEYS + DRIVE_KEYS))
    if len(set(free)) != len(free):
        raise ParameterError("--free lists a key twice")
    drive = [k for k in free if k in DRIVE_KEYS]
    arm = [k for k in free if k not in DRIVE_KEYS]
    if not arm:
        raise ParameterError("--free needs at least one of the arm's parameters ("
                             + ", ".join(FREE_KEYS) + "): the drive is fitted with the arm known")
    result = _identify_arm(records, design, free=arm, bootstrap=bootstrap, seed=seed)
    return fit_drive(result, records, drive) if drive else result


def _identify_arm(records: list[Record], design: Design, *, free: list[str], bootstrap: int,
                  seed: int) -> IdentificationResult:
    """The arm's stage of :func:`identify`."""
    free = list(free)
    held: dict[str, str] = {}
    if GAUGE in free and all(r.root_strain is None for r in records):
        free.remove(GAUGE)
        held[GAUGE] = "no record has a root_strain channel"
    if not free:
        raise ParameterError("nothing to identify: every free key was dropped")
    nominal = build_model(design, modes=PLANT_MODES, coupling="two-way", torque_law="vf")
    modes = coupled_modes(nominal, 0.0)
    for record in records:
        first_mode_period_check(record, modes[0][0])
    highest = modes[min(2, len(modes) - 1)][0] if any(
        k.endswith("[2]") for k in free) else modes[min(1, len(modes) - 1)][0]
    cutoff_hz, integrate_hz = max(2.5 * highest, 30.0), 0.2 * modes[0][0]
    channels = [prepare(r, cutoff_hz=cutoff_hz, integrate_hz=integrate_hz) for r in records]
    information = [record_information(ch, nominal, modes=3, cutoff_hz=cutoff_hz)
                   for ch in channels]
    refuse_uninformative(information)
    for i in range(1, 3):  # the second and third modes' damping need those modes excited
        key = f"model.mode_damping[{i}]"
        snrs = [info.mode_snr[i] for info in information if len(info.mode_snr) > i]
        if key in free and snrs and max(snrs) < MIN_SNR:
            free.remove(key)
            held[key] = (f"mode {i + 1} is not excited above the gauge's noise (signal-to-noise "
                         f"{max(snrs):.2g}, at least {MIN_SNR:g} needed): held at the design's "
                         "value")
    params = _Parameters(design, free)
    problem = _Problem(design, channels, params)
    start = _grid_start(problem, params, cutoff_hz)
    _check_start_explains(problem, start)
    rank, relative = fisher_information(_jacobian(problem, params.to_theta(start)))
    blind = [key for key, norm in zip(params.keys, relative, strict=True) if norm < 1e-6]
    if blind and len(blind) < len(free):
        for key in blind:
            held[key] = ("the records have no sensitivity to it (a zero column of the Fisher "
                         "information): held at the design's value")
        return _refit_without(records, design, [k for k in free if k not in blind], held, [],
                              bootstrap, seed)
    if rank == 0:
        raise ParameterError("the records tell nothing about the arm's parameters (the Fisher "
                             "information is zero)")
    result = _fit(problem, start)
    _reweight(problem, params.to_values(result.x))
    result = _fit(problem, params.to_values(result.x))
    statistical, tau = _covariance(problem, result)
    spread = _model_form_spread(problem, result, records, cutoff_hz, integrate_hz)
    values = params.to_values(result.x)
    systematic = [SYSTEMATIC.get(k, 0.0) * (1.0 if kind == "log" else abs(values[k]))
                  for k, kind in zip(params.keys, params.kinds, strict=True)]
    covariance = statistical + np.diag(spread**2 + np.square(systematic))
    widths = _relative_widths(params, result.x, covariance)
    # correlations from what the records tell (the added model-form terms are independent)
    not_separable, correlation = _separability(params.keys, statistical, widths)
    pair = "arm.youngs_modulus / arm.tip_mass"
    if any(s.startswith("arm.youngs_modulus and arm.tip_mass") for s in not_separable):
        held["arm.tip_mass"] = (f"not separable from arm.youngs_modulus by these records "
                                f"(correlation {correlation[pair]:+.3f}, tip mass +/-"
                                f"{100 * widths['arm.tip_mass']:.0f} %): held at the design's "
                                "value; excite mode 2 to separate them (mdfms-ctrl excite)")
        return _refit_without(records, design, [k for k in free if k != "arm.tip_mass"], held,
                              not_separable, bootstrap, seed)
    vague = [k for k in params.keys if k.startswith("model.mode_damping[")
             and not k.endswith("[0]") and widths[k] > VAGUE_DAMPING]
    if vague:
        for key in vague:
            held[key] = (f"the records do not tell it (+/-{100 * widths[key]:.0f} % at 95 %): "
                         "held at the design's value")
        return _refit_without(records, design, [k for k in free if k not in vague], held,
                              not_separable, bootstrap, seed)
    return dataclasses.replace(
        _result(problem, result, covariance, tau, not_separable, correlation, held, bootstrap,
                seed, information), fisher_rank=rank)


def _relative_widths(params: _Parameters, theta: NDArray, covariance: NDArray) -> dict[str, float]:
    """Each estimate's 95 % half-width relative to its value (from the Jacobian)."""
    sd = np.sqrt(np.maximum(np.diag(covariance), 0.0)) * params.jacobian_to_values(theta)
    values = params.to_values(theta)
    return {k: float(1.96 * sd[i] / max(abs(values[k]), 1e-12)) for i, k in enumerate(params.keys)}


def _refit_without(records: list[Record], design: Design, free: list[str],
                   held: dict[str, str], not_separable: list[str], bootstrap: int,
                   seed: int) -> IdentificationResult:
    """The arm's stage again with fewer free keys, what was held and found so far kept."""
    inner = _identify_arm(records, design, free=free, bootstrap=bootstrap, seed=seed)
    return dataclasses.replace(inner, not_separable=not_separable + inner.not_separable,
                               held={**held, **inner.held})


def _covariance(problem: _Problem, result: optimize.OptimizeResult) -> tuple[NDArray, float]:
    """The estimates' covariance (in the fitted coordinates): the sandwich ``A^-1 B A^-1`` with
    ``A = J^T J`` and ``B = sum_c s_c^2 tau_c J_c^T J_c`` over the channels ``c`` of every record,
    ``s_c^2`` the channel's residual variance and ``tau_c`` its integrated autocorrelation time
    (colored residuals carry less information than white ones). Returns it and the largest
    ``tau_c``."""
    r, jac = result.fun, result.jac
    a = jac.T @ jac
    b = np.zeros_like(a)
    largest = 1.0
    offset = 0
    p = len(result.x)
    for ch in problem.channels:
        for values in measured_channels(ch).values():
            rows = slice(offset, offset + len(values))
            block = r[rows]
            tau = autocorrelation_time(block)
            largest = max(largest, tau)
            variance = float(block @ block) / max(1, len(block) - p)
            b += variance * tau * (jac[rows].T @ jac[rows])
            offset += len(values)
    inverse = np.linalg.pinv(a)  # a rank-deficient J'J: its null directions get no variance
    return inverse @ b @ inverse, largest


def _model_form_spread(problem: _Problem, result: optimize.OptimizeResult,
                       records: list[Record], cutoff_hz: float, integrate_hz: float) -> NDArray:
    """How far the estimates move when the fit's filters change (the low-pass cutoff at 0.7
    times, the integrator's corner at 1.5 times) and when the position is quantised once more by
    the encoder's own step (an error in the input, which least squares does not see as noise):
    the model-form part of the uncertainty (standard deviation, fitted coordinates)."""
    low, high = problem.params.bounds()
    rng = np.random.default_rng(1)
    shifts = []
    for variant in ("filters", "encoder"):
        if variant == "filters":
            channels = [prepare(r, cutoff_hz=0.7 * cutoff_hz, integrate_hz=1.5 * integrate_hz)
                        for r in records]
        else:  # a second quantisation of the position: the error the encoder's steps make
            channels = [prepare(dataclasses.replace(r, slider_pos=r.slider_pos + quantum(
                r.slider_pos) * rng.uniform(-0.5, 0.5, len(r.slider_pos))),
                cutoff_hz=cutoff_hz, integrate_hz=integrate_hz) for r in records]
        other = _Problem(problem.design, channels, problem.params)
        other.fixed_gauge = problem.fixed_gauge
        _reweight(other, problem.params.to_values(result.x))
        refit = optimize.least_squares(other.residuals, result.x, bounds=(low, high),
                                       x_scale="jac", method="trf", max_nfev=REFIT_EVALUATIONS)
        if refit.status <= 0:
            problem.unconverged_refits += 1
        shifts.append(refit.x - result.x)
    return np.sqrt(np.sum(np.square(shifts), axis=0))


def _separability(keys: list[str], covariance: NDArray, widths: dict[str, float]
                  ) -> tuple[list[str], dict[str, float]]:
    sd = np.sqrt(np.maximum(np.diag(covariance), 1e-300))
    corr = covariance / np.outer(sd, sd)
    correlation, sentences = {}, []
    for i in range(len(keys)):
        for j in range(i + 1, len(keys)):
            value = float(np.clip(corr[i, j], -1, 1))
            correlation[f"{keys[i]} / {keys[j]}"] = value
            if abs(value) > NOT_SEPARABLE and max(widths[keys[i]], widths[keys[j]]) > VAGUE:
                sentences.append(f"{keys[i]} and {keys[j]} are not separable by these records "
                                 f"(correlation {value:+.3f}; 95 % half-widths "
                                 f"{100 * widths[keys[i]]:.1f} % and "
                                 f"{100 * widths[keys[j]]:.1f} %)")
    return sentences, correlation


def _bootstrap(problem: _Problem, result: optimize.OptimizeResult, samples: int, seed: int,
               block: int) -> NDArray:
    """Standard deviations of the estimates (fitted coordinates) over moving-block residual
    resamples refitted from the optimum."""
    if samples < 2:
        return np.full(len(result.x), np.nan)
    rng = np.random.default_rng(seed)
    values = problem.params.to_values(result.x)
    predictions = problem.predictions(values)
    originals = [(ch.strain, ch.accel_filtered) for ch in problem.channels]
    estimates = []
    low, high = problem.params.bounds()
    try:
        for _ in range(samples):
            for ch, pred in zip(problem.channels, predictions, strict=True):
                for name in measured_channels(ch):
                    measured = ch.strain if name == "root_strain" else ch.accel_filtered
                    residual = measured - pred[name]
                    synthetic = pred[name] + _resample_blocks(residual, block, rng)
                    if name == "root_strain":
                        ch.strain = synthetic
                    else:
                        ch.accel_filtered = synthetic
            refit = optimize.least_squares(problem.residuals, result.x, bounds=(low, high),
                                           x_scale="jac", method="trf",
                                           max_nfev=REFIT_EVALUATIONS)
            if refit.status <= 0:
                problem.unconverged_refits += 1
            estimates.append(refit.x)
            for ch, (strain, accel) in zip(problem.channels, originals, strict=True):
                ch.strain, ch.accel_filtered = strain, accel
    finally:
        for ch, (strain, accel) in zip(problem.channels, originals, strict=True):
            ch.strain, ch.accel_filtered = strain, accel
    return np.std(np.array(estimates), axis=0, ddof=1)


def _resample_blocks(residual: NDArray, block: int, rng: np.random.Generator) -> NDArray:
    n = len(residual)
    block = int(min(max(block, 1), max(1, n // 4)))
    starts = rng.integers(0, n - block + 1, size=math.ceil(n / block))
    return np.concatenate([residual[s:s + block] for s in starts])[:n]


def _result(problem: _Problem, result: optimize.OptimizeResult, covariance: NDArray, tau: float,
            not_separable: list[str], correlation: dict[str, float], held: dict[str, str],
            bootstrap: int, seed: int, information: Sequence[RecordInformation]
            ) -> IdentificationResult:
    params = problem.params
    theta = result.x
    values = params.to_values(theta)
    derivative = params.jacobian_to_values(theta)
    sd_theta = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    # blocks of half a second of the most finely sampled record, or the residuals' correlation
    block = max(round(tau), round(0.5 / min(ch.record.dt for ch in problem.channels)))
    sd_boot = _bootstrap(problem, result, bootstrap, seed, block)
    intervals, errors = {}, {}
    for i, key in enumerate(params.keys):
        kind = params.kinds[i]
        width = max(sd_theta[i], 0.0 if not np.isfinite(sd_boot[i]) else sd_boot[i])
        if kind == "log":  # (an exponent past a double's range: that side is unbounded)
            intervals[key] = (float(math.exp(max(theta[i] - 1.96 * width, -700.0))),
                              float(math.exp(min(theta[i] + 1.96 * width, 700.0))))
        else:
            intervals[key] = (float(theta[i] - 1.96 * width), float(theta[i] + 1.96 * width))
        errors[key] = (float(sd_theta[i] * derivative[i]),
                       float(sd_boot[i] * derivative[i]) if np.isfinite(sd_boot[i]) else math.nan)
    calibrated = _design_with(problem.design, values)
    predictions = problem.predictions(values)
    fit, warnings = [], []
    for ch, pred in zip(problem.channels, predictions, strict=True):
        for name, measured in measured_channels(ch).items():
            residual = pred[name] - measured
            spread = float(np.std(measured))
            fit.append({"record": ch.record.source, "channel": name,
                        "nrmse": float(np.sqrt(np.mean(residual**2))) / spread,
                        "vaf_pct": explained_variance(measured, pred[name])})
    for ch, pred, info in zip(problem.channels, predictions, information, strict=True):
        if ch.strain is None or not info.noise_rms:
            continue
        left = float(np.std(ch.strain - pred["root_strain"]))
        if left > RESIDUAL_NOISE_RATIO * info.noise_rms:
            warnings.append(f"{ch.record.source}: the fit leaves a strain residual "
                            f"{left / info.noise_rms:.1f} times the gauge's noise: something the "
                            "model does not hold (a nonlinearity, a loose clamp, a record of "
                            "another rig's arm)")
    if problem.unconverged_refits:
        warnings.append(f"{problem.unconverged_refits} refits of the intervals stopped at their "
                        f"limit of {REFIT_EVALUATIONS} evaluations: the intervals may be narrower "
                        "than the records allow")
    modes = _modes_table(problem, result, covariance, calibrated)
    responses = [_frequency_response(ch, problem.model(values), values.get(
        GAUGE, problem.fixed_gauge)) for ch in problem.channels]
    return IdentificationResult(
        design=calibrated, estimates=values, intervals=intervals, standard_errors=errors,
        correlation=correlation, not_separable=not_separable, held=held, fit=fit, modes=modes,
        frequency_response=responses, records=[ch.record.source for ch in problem.channels],
        predictions=predictions,
        measured=[{"t": ch.record.t, **measured_channels(ch)} for ch in problem.channels],
        information=list(information), warnings=warnings)


def _modes_table(problem: _Problem, result: optimize.OptimizeResult, covariance: NDArray,
                 calibrated: Design) -> list[dict[str, Any]]:
    """The coupled plant's modes of the calibrated design beside the design's, with the
    frequencies' intervals by the delta method."""
    params = problem.params
    design_modes = coupled_modes(build_model(problem.design, modes=PLANT_MODES, torque_law="vf"),
                                 0.0)
    fitted = coupled_modes(build_model(calibrated, modes=PLANT_MODES, torque_law="vf"), 0.0)
    count = 3
    gradients = np.zeros((count, len(result.x)))
    for j in range(len(result.x)):
        step = 1e-6 * max(1.0, abs(result.x[j]))
        shifted = result.x.copy()
        shifted[j] += step
        moved = coupled_modes(build_model(_design_with(problem.design, params.to_values(shifted)),
                                          modes=PLANT_MODES, torque_law="vf"), 0.0)
        gradients[:, j] = [(moved[i][0] - fitted[i][0]) / step for i in range(count)]
    rows = []
    for i, ((f0, z0), (f1, z1)) in enumerate(zip(design_modes, fitted, strict=True)):
        row = {"index": i + 1, "design_freq_hz": f0, "identified_freq_hz": f1,
               "design_damping": z0, "identified_damping": z1}
        if i < count:
            sd = float(np.sqrt(max(gradients[i] @ covariance @ gradients[i], 0.0)))
            row["freq_interval_hz"] = [f1 - 1.96 * sd, f1 + 1.96 * sd]
        rows.append(row)
    return rows


def _frequency_response(channels: Channels, model: CoupledModel, gauge: float
                        ) -> dict[str, NDArray]:
    """Empirical slider position -> strain (Welch cross-spectra) and the fitted model's."""
    record = channels.record
    fs = 1.0 / record.dt
    if record.root_strain is None:
        return {}
    nperseg = int(min(2**14, max(256, len(record.t) // 4)))
    y = record.slider_pos - np.mean(record.slider_pos)
    f, pyy = signal.welch(y, fs=fs, nperseg=nperseg)
    _, pys = signal.csd(y, record.root_strain, fs=fs, nperseg=nperseg)
    _, coherence = signal.coherence(y, record.root_strain, fs=fs, nperseg=nperseg)
    keep = (f > 0) & (f <= min(fs / 2, 4 * model.arm_frequencies[min(2, model.modes - 1)]
                               / (2 * math.pi)))
    s = 2j * math.pi * f[keep]
    zeta = model.design.model.damping(model.modes)
    response = np.zeros(len(s), dtype=complex)
    for w, z, g, sg in zip(model.arm_frequencies, zeta, model.modal_coupling, model.strain_gain,
                           strict=True):
        response += sg * (-g * s * s) / (s * s + 2 * z * w * s + w * w)
    return {"freq_hz": f[keep], "measured": pys[keep] / np.maximum(pyy[keep], 1e-300),
            "coherence": coherence[keep], "model": gauge * response}


