"""The on-line estimate of the arm from the strain of a move under way (the re-planner's eyes).

An :class:`Arm` is the nominal arm with its stiffness, damping and end effector changed: the
first-mode frequency error ``e`` of its stiffness (Young's modulus scaled by ``(1 + e)^2``), the
damping ratio ``zeta`` of every mode and the end-effector mass ``m``. :class:`ArmEstimator` keeps the
record of the move (the commands the loop sent, in the reference model's terms, and the strain
gauge's samples) and fits the arm to it by output error (docs/notes, note 13)::

    arm_hat = argmin sum_j (strain_j - strain_j(arm))^2 + priors on zeta and m

where ``strain_j(arm)`` is the root strain of the arm's linear reference model (V/f, two-way) under
those commands: the held commands convolved with its zero-order-hold response, less each sample's
slew ramp (:meth:`ArmEstimator.strain_predictions`). A grid over ``e`` starts a bounded
Gauss-Newton fit of all three (SciPy ``least_squares``).
"""

from __future__ import annotations

import math
from collections import OrderedDict
from collections.abc import Callable, Hashable, Sequence
from typing import Generic, NamedTuple, TypeVar

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, optimize

from ..model.metrics import Tolerances
from ..model.parameters import Design
from ..model.plant import build_model, linear_model
from .tuning import estimator_priors

__all__ = ["Arm", "ArmEstimator", "HeldResponse"]


class Arm(NamedTuple):
    """An arm as the estimator sees it: the first-mode frequency error of the nominal arm's
    stiffness (Young's modulus scaled by ``(1 + error)^2``), the damping ratio of every mode and
    the end-effector mass, kg."""

    error: float
    zeta: float
    mass: float


BASE_ZETA = 0.01
"""The damping ratio of the reference model the estimator scales to every arm of one end-effector
mass (:meth:`ArmEstimator.strain_model`)."""

STEPS = (1e-4, 1e-4, 1e-4)
"""The fit's finite-difference steps in each of :class:`Arm`'s fields."""

MAX_KEPT_RESPONSES = 512
"""Responses of arms the fits tried that are kept between estimates (the least recently used go
first; those of the first estimate's grid, made at design time, stay)."""


class HeldResponse(NamedTuple):
    """An arm's root-strain response (:meth:`ArmEstimator.held_response`)."""

    held: NDArray  # to a unit command held over a sample, per sample from lag 0
    rates: NDArray  # the continuous model's eigenvalues (1/s) that reach the strain
    weights: NDArray  # each one's residue from the supply frequency to the strain


K = TypeVar("K", bound=Hashable)
V = TypeVar("V")


class _Kept(Generic[K, V]):
    """A mapping that keeps at most ``size`` entries besides the pinned ones (least recently used
    out), and forgets all but the pinned ones on :meth:`forget`."""

    def __init__(self, size: int) -> None:
        self._size = size
        self._pinned: dict[K, V] = {}
        self._recent: OrderedDict[K, V] = OrderedDict()

    def get(self, key: K) -> V | None:
        if key in self._pinned:
            return self._pinned[key]
        value = self._recent.get(key)
        if value is not None:
            self._recent.move_to_end(key)
        return value

    def put(self, key: K, value: V, *, pin: bool = False) -> None:
        if pin or key in self._pinned:
            self._pinned[key] = value
            self._recent.pop(key, None)
            return
        self._recent[key] = value
        self._recent.move_to_end(key)
        while len(self._recent) > self._size:
            self._recent.popitem(last=False)

    def forget(self) -> None:
        self._recent.clear()

    def __len__(self) -> int:
        return len(self._pinned) + len(self._recent)


class ArmEstimator:
    """The record of a move under way and the arm that fits it.

    Parameters
    ----------
    arm_at
        The design of an :class:`Arm` (the nominal design with its stiffness, damping and
        end-effector mass changed; a NaN field keeps the design's).
    dt
        The loop's sample time, s.
    modes
        Modes of the reference model the strain is predicted on.
    band, grid
        The fit searches the first-mode error within ``+/- band``, starting from the best of a
        grid ``grid`` apart (fractions).
    samples
        Samples of the longest record an estimate is made of at design time (the held responses
        of the first grid are made that long).
    law
        The torque law of the arms' models (:attr:`~mdfms_ctrl.control.spec.MoveSpec.model_law`):
        ``"vf"``, or ``"dq"`` with the induction machine's flux states.

    Attributes
    ----------
    zeta, mass
        The nominal arm's damping ratio and end-effector mass (kg): the priors' centres.
    priors
        Their standard deviations and weight, scaled to the arm and the band
        (:func:`~mdfms_ctrl.control.tuning.estimator_priors`).
    """

    def __init__(self, arm_at: Callable[[Arm], Design], *, dt: float, modes: int, band: float,
                 grid: float, samples: int, law: str = "vf") -> None:
        self._arm_at = arm_at
        self.law = law
        self.dt, self.modes, self.band, self.grid = dt, modes, band, grid
        self._samples = samples
        self._responses: _Kept[Arm, HeldResponse] = _Kept(MAX_KEPT_RESPONSES)
        self._bases: _Kept[float, tuple[NDArray, NDArray, NDArray]] = _Kept(8)  # by mass, kg
        nominal = arm_at(Arm(0.0, math.nan, math.nan))
        self.zeta = float(nominal.model.damping(1)[0])
        self.mass = float(nominal.arm.tip_mass)
        self.priors = estimator_priors(nominal, band, Tolerances().tip)
        # the damping's range holds the design's (an undamped arm's 0 and heavily damped ones)
        self._zeta_limits = (min(1e-4, self.zeta), max(0.2, self.zeta))
        self._nominal_frequency = float(build_model(nominal, modes=1, coupling="two-way",
                                                    torque_law=law).arm_frequencies[0])
        for error in self.search_grid():  # the first estimate's grid, made at design time
            self.held_response(Arm(float(error), self.zeta, self.mass), pin=True)
        self.reset()

    def design_of(self, arm: Arm) -> Design:
        """The design of ``arm``."""
        return self._arm_at(arm)

    @property
    def nominal(self) -> Arm:
        """The nominal arm."""
        return Arm(0.0, self.zeta, self.mass)

    def reset(self) -> None:
        """An empty record; the responses of arms the fits tried forgotten (the grid's stay)."""
        self.inputs: list[tuple[float, float, float]] = []
        self.strain: list[float] = []
        self._responses.forget()
        self._bases.forget()

    def record(self, held: float, step: float, tau: float, strain: float) -> None:
        """One sample: the held command in the model's terms (Hz), the step the drive slewed
        through at its start (Hz) and the time it took (s), and the gauge's strain."""
        self.inputs.append((held, step, tau))
        self.strain.append(float(strain))

    def keep_first(self, samples: int) -> None:
        """Drop the record after its first ``samples`` samples."""
        del self.inputs[samples:], self.strain[samples:]

    def search_grid(self) -> NDArray:
        """The first-mode errors of the fit's first search."""
        return np.arange(-self.band, self.band + 1e-12, self.grid)

    def held_response(self, arm: Arm, samples: int = 0, *, pin: bool = False) -> HeldResponse:
        """The root strain's response of ``arm`` (the reference model) to a unit model command
        held over one sample, sample by sample (for a record of ``samples``, at least the design's
        longest), and its continuous modes (the eigenvalues of ``A`` and each one's weight from
        the input to the strain) for the drive's slew (:meth:`strain_predictions`).

        Both from one eigendecomposition of the continuous model: with mode ``m``'s eigenvalue
        ``l`` and weight ``w``, the zero-order hold's response is ``h_0 = 0`` and ``h_j = sum_m
        w e^(l dt (j - 1)) (e^(l dt) - 1) / l`` (``dt`` at ``l = 0``), python-control's ZOH model
        (``linear_model(..., dt=dt)``) exactly (tests/test_replanning.py), without a second
        model and eigendecomposition for every arm the fit tries."""
        key = Arm(*(round(float(v), 7) for v in arm))
        known = self._responses.get(key)
        if known is None or len(known.held) < samples:
            a, b, c = self.strain_model(key)
            rates, basis = np.linalg.eig(a)
            weights = (c @ basis) * np.linalg.solve(basis, b)
            # not the slider's position; of a complex pair the upper one, twice (the strain is
            # the real part of the sum, and LAPACK returns a real matrix's pairs conjugate)
            keep = (np.abs(weights) > 1e-12 * np.abs(weights).max()) & (rates.imag >= 0)
            rates, weights = rates[keep], np.where(rates.imag > 0, 2.0, 1.0)[keep] * weights[keep]
            x = rates * self.dt
            hold = np.where(np.abs(x) < 1e-8, self.dt, np.expm1(x) / np.where(x == 0, 1, rates))
            powers = np.exp(x)[None, :] ** np.arange(max(self._samples, samples - 1))[:, None]
            held = np.concatenate([[0.0], np.real(powers @ (weights * hold))])
            known = HeldResponse(held, rates, weights)
            self._responses.put(key, known, pin=pin)
        return known

    def strain_model(self, arm: Arm) -> tuple[NDArray, NDArray, NDArray]:
        """``A``, ``b`` (from the supply frequency) and ``c`` (to the root strain) of ``arm``'s
        continuous reference model (V/f, two-way, :attr:`modes` modes).

        Built once per end-effector mass, at the nominal stiffness and a damping ratio of
        :data:`BASE_ZETA`, and scaled for the rest: the assumed modes' stiffness is ``E I`` times
        a fixed matrix (:func:`~mdfms_ctrl.model.beam.rayleigh_ritz`) and the mass does not depend
        on ``E``, so Young's modulus times ``(1 + e)^2`` leaves the mode shapes (and with them the
        coupling and the strain gains) as they are and takes every ``omega_i`` to ``(1 + e)
        omega_i``. In ``A`` (docs/model.md, section 4: the rows of ``omega'`` and ``eta''`` are
        ``M^-1 [-diag(omega^2) eta - diag(2 zeta omega) eta']``) the modal stiffness columns then
        scale by ``(1 + e)^2`` and the damping columns by ``(1 + e) zeta / zeta_base``: the same
        matrices as :func:`~mdfms_ctrl.model.plant.build_model` of that arm to rounding
        (tests/test_replanning.py), for a tenth of its cost (the fit tries a dozen arms an
        estimate). An arm with a non-finite damping or mass is built whole."""
        if not (math.isfinite(arm.zeta) and math.isfinite(arm.mass)):
            return self._built_strain_model(arm)
        base = self._bases.get(arm.mass)
        if base is None:
            base = self._built_strain_model(Arm(0.0, BASE_ZETA, arm.mass))
            self._bases.put(arm.mass, base, pin=arm.mass == self.mass)
        a, b, c = base
        n = self.modes
        dynamic = [1, *range(2 + n, 2 + 2 * n)]  # the rows of omega' and eta''
        a = a.copy()
        a[np.ix_(dynamic, range(2, 2 + n))] *= (1 + arm.error) ** 2
        a[np.ix_(dynamic, range(2 + n, 2 + 2 * n))] *= (1 + arm.error) * arm.zeta / BASE_ZETA
        return a, b, c

    def _built_strain_model(self, arm: Arm) -> tuple[NDArray, NDArray, NDArray]:
        """:meth:`strain_model` from :func:`~mdfms_ctrl.model.plant.build_model` of the arm."""
        model = build_model(self._arm_at(arm), modes=self.modes, coupling="two-way",
                            torque_law=self.law)
        continuous = linear_model(model, supply_freq=0.0)
        b = continuous.B[:, continuous.input_labels.index("supply_freq")]
        c = continuous.C[continuous.output_labels.index("root_strain")]
        return np.asarray(continuous.A), np.asarray(b), np.asarray(c)

    def strain_prediction(self, arm: Arm) -> NDArray:
        """The root strain of ``arm`` under the record's commands, one value per sample
        (:meth:`strain_predictions` of the one arm)."""
        return self.strain_predictions([arm])[0]

    def strain_predictions(self, arms: Sequence[Arm]) -> NDArray:
        """The root strain of each of ``arms`` under the record's commands, one row per arm and
        one value per sample: the held commands ``v_j`` convolved with the held-sample response,
        less each sample's slew ramp ``d_j (1 - t / tau_j)``.

        The ramp acts on mode ``m`` (eigenvalue ``l``, weight ``w``) at the sample's end as
        ``d_j e^(l dt) int_0^tau e^(-l s) (1 - s / tau) ds = d_j e^(l dt) (x - 1 + e^-x) /
        (l^2 tau)`` with ``x = l tau`` (exact, for every mode however fast), and on the strain
        ``k - j - 1`` samples later through ``w e^(l dt (k - j - 1))``: a first-order recursion
        per mode, every arm's and mode's in one (the modes padded to the most any arm has, with
        weight 0): the estimator's grid and the Jacobian's steps are one evaluation each."""
        n = len(self.strain)
        if n == 0:
            return np.zeros((len(arms), 0))
        inputs = np.asarray(self.inputs, dtype=float).reshape(-1, 3)[:n]
        responses = [self.held_response(arm, n) for arm in arms]
        count, modes = len(responses), max(len(r.rates) for r in responses)
        rates = np.full((count, modes), -1.0 + 0j)  # a padded mode: any rate, weight 0
        weights = np.zeros((count, modes), dtype=complex)
        for i, r in enumerate(responses):
            rates[i, :len(r.rates)], weights[i, :len(r.rates)] = r.rates, r.weights
        held = np.stack([r.held[:n] for r in responses])
        # v convolved with each held response: sum_i h_i v_(k-i), v's lower Toeplitz matrix
        strain = held @ linalg.toeplitz(inputs[:, 0], np.zeros(n)).T
        tau = inputs[:, 2, None, None]
        x = rates * tau  # samples x arms x modes
        decay = np.exp(rates * self.dt)
        # e^(l dt) (x - 1 + e^-x) / (l^2 tau), written without e^-x alone (a fast real pole),
        # and by its series where x is small (0 where the drive did not slew)
        ramp = ((decay * (x - 1) + np.exp(rates * (self.dt - tau)))
                / (rates**2 * np.where(tau > 0, tau, 1.0)))
        small = np.abs(x) < 1e-4
        if small.any():
            series = decay * tau * (0.5 - x / 6 + x * x / 24)
            ramp[small] = series[small]
        kicks = inputs[:, 1, None, None] * ramp
        state = np.zeros((count, modes), dtype=complex)
        seen = np.empty((max(n - 1, 0), count, modes), dtype=complex)
        for j in range(n - 1):  # the state after sample j, seen from j + 1 on
            state = decay * state + kicks[j]
            seen[j] = state
        lost = np.zeros((count, n))
        lost[:, 1:] = np.einsum("jkm,km->kj", seen, weights).real
        return strain - lost

    def _residuals(self, theta: NDArray) -> NDArray:
        return self._residuals_of(np.asarray(theta, dtype=float)[None, :])[0]

    def _residuals_of(self, thetas: NDArray) -> NDArray:
        """The fit's residuals of each arm (a row of ``thetas``), one row each."""
        strain = np.asarray(self.strain)
        ok = np.isfinite(strain)
        # in the priors' strain (the seed: microstrain): residuals of order one, which
        # least_squares' tolerances expect; the priors on the damping and the mass, each worth
        # one sample that far off per standard deviation, hold the first estimates (a few
        # samples, three parameters) near the design (EstimatorPriors)
        p = self.priors
        data = (strain - self.strain_predictions([Arm(*t) for t in thetas]))[:, ok] / p.strain
        prior = np.column_stack([(thetas[:, 1] - self.zeta) / p.zeta,
                                 (thetas[:, 2] - self.mass) / p.mass])
        return np.hstack([data, prior])

    def _jacobian(self, theta: NDArray) -> NDArray:
        """Forward differences of :meth:`_residuals` (absolute steps: the first-mode error is
        often near 0), the point and its steps in one evaluation."""
        theta = np.asarray(theta, dtype=float)
        rows = self._residuals_of(np.vstack([theta, theta + np.diag(STEPS)]))
        return ((rows[1:] - rows[0]) / np.array(STEPS)[:, None]).T

    def output_errors(self, arms: Sequence[Arm]) -> NDArray:
        """:meth:`output_error` of each of ``arms``, in one evaluation."""
        data = self._residuals_of(np.array(arms, dtype=float))[:, :-2]  # without the priors
        return self.priors.strain**2 * np.einsum("ij,ij->i", data, data)

    def output_error(self, arm: Arm) -> float:
        """The sum of squared strain errors of ``arm`` over the record."""
        return float(self.output_errors([arm])[0])

    def estimate(self, last: Arm | None = None) -> tuple[Arm, Arm]:
        """The arm (first-mode error, damping ratio, end-effector mass) that fits the record
        best, and the standard deviation of each (module docstring).

        A grid over the first-mode error (``grid`` apart within ``+/- band``, the design's
        damping and mass) starts a bounded Gauss-Newton fit of all three (SciPy
        ``least_squares``), from ``last`` (the last estimate) instead if it fits the record
        better; the standard deviations are Gauss-Newton's, ``s^2 (J'J)^-1`` with ``s^2`` the
        residual's variance: lower bounds when the model is not the plant. The mass shows in the
        strain's level (the root moment under an acceleration does not depend on the stiffness),
        the first mode's frequency in its timing."""
        grid = self.search_grid()
        costs = self.output_errors([Arm(float(e), self.zeta, self.mass) for e in grid])
        start = Arm(float(grid[int(np.argmin(costs))]), self.zeta, self.mass)
        best = start.error
        if last is not None and self.output_error(last) < min(costs):
            start = last
        low_zeta, high_zeta = self._zeta_limits
        low, high = [-self.band, low_zeta, 0.0], [self.band, high_zeta, self.priors.mass_limit]
        # a last estimate on the range's edge can be a rounding outside it (0.4 - 1e-16)
        fit = optimize.least_squares(
            self._residuals, np.clip(np.array(start), low, high), jac=self._jacobian,
            bounds=(low, high),
            x_scale=[0.01, 0.01, 0.01 + 0.1 * self.mass], xtol=1e-5)
        found = Arm(*(float(v) for v in fit.x))
        dof = max(1, fit.fun.size - 2 - 3)
        data = fit.fun[:-2]
        variance = float(data @ data) / dof  # microstrain^2, as the Jacobian's
        try:
            sigma = Arm(*np.sqrt(variance * np.diag(np.linalg.inv(fit.jac.T @ fit.jac))))
        except (np.linalg.LinAlgError, ValueError):
            sigma = Arm(math.inf, math.inf, math.inf)
        if not all(math.isfinite(v) for v in found):
            return Arm(best, self.zeta, self.mass), Arm(math.inf, math.inf, math.inf)
        return found, Arm(*(v if math.isfinite(v) else math.inf for v in sigma))

    def at_range_edge(self, arm: Arm) -> bool:
        """Whether ``arm``'s first-mode error is at the edge of the search (the arm may be
        farther off than the estimator looks)."""
        return abs(arm.error) >= self.band - 0.5 * self.grid

    def frequency_error(self, arm: Arm) -> float:
        """The first-mode frequency of ``arm`` relative to the nominal one, less 1."""
        model = build_model(self._arm_at(arm), modes=1, coupling="two-way", torque_law=self.law)
        return float(model.arm_frequencies[0]) / self._nominal_frequency - 1
