"""The move a controller is made for, and the defaults every controller takes from the design.

:class:`MoveSpec` holds the move (distance, limits, profile) and how it is run (sample time, model
sizes, horizons, bands, delays); its fields left ``None`` are taken from the design and the
controller by :meth:`MoveSpec.for_controller` (the API and the command line take the same
defaults). :class:`ControllerSetup` is a controller ready to run with what it was built from; the
design model and the simulated plant of a spec are :func:`design_model` and :func:`plant_for`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from ..checks import check_integer, check_number
from ..errors import ParameterError
from ..model.closed_loop import (
    Controller,
)
from ..model.drive import drive_constants
from ..model.metrics import Tolerances
from ..model.parameters import Design
from ..model.plant import CoupledModel, build_model
from .latency import LATENCY_CLOCKS
from .lqg import LQGDesign
from .moves import Move, s_curve_move, trapezoidal_move
from .mpc import MPC_SOLVERS
from .planner import MovePlan, rigid_minimum_time
from .shaping import SHAPER_KINDS, Shaper
from .tuning import (
    BANK_ROLL_OFF_RATIO,
    DELAY_ROLL_OFF_RATIO,
    HORIZON_PERIODS,
    LQG_REFERENCES,
    arm_scales,
    design_modes,
    lightly_damped,
    quasi_static_tip,
    robust_plan_sample_time,
    roll_off_corner,
    sample_time,
    settle_time,
    tip_bound,
)

__all__ = [
    "CONTROLLERS",
    "DEFAULT_BAND",
    "FEEDBACK_CONTROLLERS",
    "IGNORED_BY_MOVES",
    "MAX_HORIZON_SAMPLES",
    "MIN_SAMPLE_TIME",
    "MODEL_BANK",
    "MODEL_LAWS",
    "MPC_STRIDE_SAMPLES",
    "ControllerSetup",
    "MoveSpec",
    "bank_for_band",
    "check_controller_name",
    "default_roll_off",
    "default_sample_time",
    "design_model",
    "flux_model_law",
    "move_band",
    "move_ignores",
    "plain_vf_plant",
    "plan_move",
    "plant_for",
    "plant_law",
    "scale_first_mode",
]

CONTROLLERS = ("unshaped", *SHAPER_KINDS, "lqr", "lqg", "mpc", "mpc-bank", "mpc-plan",
               "robust-plan", "mpc-replan")


def check_controller_name(name: str) -> None:
    """Refuse a ``name`` that is not one of :data:`CONTROLLERS` (one line naming them)."""
    if name not in CONTROLLERS:
        raise ParameterError(f"controller = {name!r} is not one of " + ", ".join(CONTROLLERS))


MODEL_LAWS = ("vf", "dq")
"""The torque laws of the controllers' linear models (:attr:`MoveSpec.model_law`)."""

FLUX_MODEL_CONTROLLERS = ("lqr", "lqg", "mpc", "mpc-bank", "mpc-plan", "mpc-replan", "robust-plan")
"""The controllers whose linear models take the induction machine's flux dynamics where the plant
is the ``dq`` machine under the flux-holding inverter (:func:`flux_model_law`)."""

MIN_SAMPLE_TIME = 5e-4
"""The shortest controller sample time, s: 0.5 ms (the MPC's 0.5 s horizon is then its largest,
1000 samples)."""

MODEL_BANK = (-0.3, -0.275, -0.25, -0.225, -0.2, -0.175, -0.15, -0.125, -0.1, -0.05, 0.0, 0.1, 0.2,
              0.3)
"""The adaptive MPC's first-mode frequency errors over a band of +/-30 % (:data:`DEFAULT_BAND`):
2.5 % apart where the arm is soft (a 2.5 % mismatch there costs about 0.5 s of settling), 10 %
where it is stiff (docs/notes, note 8). A move over another band takes these scaled to it
(:func:`bank_for_band`)."""

FEEDBACK_CONTROLLERS = ("lqr", "lqg", "mpc", "mpc-bank", "mpc-plan", "robust-plan", "mpc-replan")
"""The controllers sampled at the feedback rate (the planners with them: their plans are the MPCs')."""

def default_sample_time(name: str, design: Design | None = None, *, plant_modes: int = 6,
                        a_max: float | None = None) -> float:
    """The controller's default sample time on ``design`` (``None``: the seed design, as the
    command line takes it without ``--design``): the first-mode period over 80 for the feedback
    designs and the planners, over 40 for the open-loop commands, rounded down to one of
    :data:`~mdfms_ctrl.control.tuning.SAMPLE_TIME_STEPS` times a power of ten
    (:func:`~mdfms_ctrl.control.tuning.sample_time`; the seed: 5 and 10 ms).

    At 40 samples per period the arm's third and fourth modes alias onto the feedback's band on
    plants whose frequencies are 20 % off, and the seed's LQG loses stability there; at 80 it stays
    stable over +/-36 % (tests/test_lqg.py; docs/controllers.md).
    """
    if design is None:
        from ..model.parameters import seed_design
        design = seed_design()
    excitation = 0.0
    if a_max is not None:  # the move's: the open loop's step shrinks for a more excited arm
        excitation = quasi_static_tip(design, a_max, plant_modes)[0] / Tolerances().tip
    return sample_time(name in FEEDBACK_CONTROLLERS, design, shortest=MIN_SAMPLE_TIME,
                       plant_modes=plant_modes, excitation=excitation)


IGNORED_BY_MOVES = {
    "model.modes": "the simulated plant has MoveSpec.plant_modes (6) modes and the controllers "
                   "their own model sizes",
    "model.coupling": "the simulated plant is always the two-way coupled one",
    "model.torque_law": "the simulated plant runs on the Kloss law, or on the induction "
                        'machine\'s flux dynamics with "dq"',
}
"""Design keys that change nothing a simulated move uses, and why (``move``, ``export`` and
``sweep`` refuse them)."""

MPC_STRIDE_SAMPLES = 5
"""The MPC's state constraints are imposed every this many samples (``MPCSettings.constraint_stride``):
its horizon must span at least one stride."""

MAX_HORIZON_SAMPLES = 400
"""The longest MPC horizon, samples: the condensed QP is dense in its ``N`` corrections (its set-up
grows as ``N^3``, each step as ``N^2``; the C export's generated solver with it), and 400 samples
are 2 s at 5 ms, longer than any move's settling needs to look ahead."""


@dataclass(frozen=True)
class MoveSpec:
    """A rest-to-rest move and how it is run.

    Attributes
    ----------
    distance, v_max, a_max
        Travel (m), speed limit (m/s), acceleration limit (m/s^2).
    profile
        ``"trapezoid"`` or ``"s-curve"`` (with ``j_max`` in m/s^3).
    dt
        Controller sample time, s; ``None`` (the default): the controller's own
        (:func:`default_sample_time`, :meth:`for_controller`), as the command line takes it.
    design_modes, plant_modes
        Modes of the controller's design model (shapers, plans, reference; ``None``: every mode
        whose quasi-static tip deflection under ``a_max`` exceeds a fifth of the settling
        tolerance, at least two, :func:`~mdfms_ctrl.control.tuning.design_modes`) and of the
        simulated plant.
    lqg_modes
        Modes of the LQG's filter and regulator model (docs/controllers.md: one mode is what
        stays stable and settles over +/-30 % first-mode frequency error on the 6-mode plant).
    reference_modes
        Modes of the nominal model that predicts the planned move's sensor signals, from which the
        LQG's filter estimates the deviation.
    tip_tolerance
        The settling tolerance on the tip the EI family's ``V`` is chosen for, m (``None``: the
        settling metric's, 0.1 mm; :func:`~mdfms_ctrl.control.tuning.ei_tolerance`).
    settle_time
        Seconds simulated after the planned move ends (``None``: eight first-mode periods, at
        least 3.5 s; :func:`~mdfms_ctrl.control.tuning.settle_time`).
    tip_bound
        The MPC's and the planner's bound on the tip deflection, m (``None``: the design's
        ``arm.max_tip_deflection``, else the arm's strength;
        :func:`~mdfms_ctrl.control.tuning.tip_bound`).
    model_bank
        First-mode frequency errors of the adaptive MPC's models (docs/notes, note 8);
        it must hold 0 (the nominal model); ``(0.0,)`` is the single-model MPC. ``None`` (the
        default): :data:`MODEL_BANK` scaled to the move's band (:func:`bank_for_band`).
    robust_band
        The first-mode frequency error (a fraction, 0.3 for +/-30 %) the move must cover:
        ``robust-plan``'s residual vibration stays within the tolerance over it
        (docs/notes, note 11), and ``mpc-replan`` estimates the arm over
        :func:`~mdfms_ctrl.control.replanning.estimator_band` of it. ``None`` (the default): the
        design's ``model.first_mode_uncertainty``, else :data:`DEFAULT_BAND` (:func:`move_band`).
    mpc_horizon
        The MPC's prediction horizon, s (``None``: 1.155 first-mode periods, whole samples, 0.5 s
        on the seed; a third of that settles the measured moves the same and halves the step:
        docs/deploy.md).
    payload_bank
        End-effector masses (kg) the adaptive MPC adds models for, each with its own plan: the
        parts a pick-and-place cell may pick (the controller is not told which, or when;
        docs/notes, note 12). Empty by default.
    compute_delay
        The loop's computation delay the LQR, LQG and MPCs are designed for, samples: each command
        reaches the drive this many samples after the measurement it answers, and the
        controller predicts across it (docs/notes, note 14). It is the controller's
        knowledge; the simulated loop's own delay is ``delay_samples`` of
        :func:`simulate_move`. 0 by default.
    latency
        What ``mpc-replan``'s (and ``mpc``'s) re-plans are timed by: ``"model"`` (the default:
        each is done within the latency it is given, so a move gives the same numbers on every
        machine, executor and load) or ``"wall"`` (measured on this computer: late ones are
        applied when ready; :mod:`~mdfms_ctrl.control.latency`).
    strain_roll_off
        Cutoff (Hz) of the low-pass the LQR, LQG and MPC filters see the root strain through
        (:func:`~mdfms_ctrl.control.lqg.roll_off_filter`, its states in the filter's model); 0 for none;
        ``None`` (the default): :func:`default_roll_off`, from the arm's two lowest modes for the
        MPC bank and for the others with a computation delay, none without.
        It keeps the arm's higher modes, which the one-mode filter leaves out, from being fed
        back across the delay (docs/notes, note 14).
    lqg_reference
        The move the LQR and LQG track: ``"zvd"`` (the trapezoid ZVD-shaped on the design model:
        robust by itself, a first-mode period longer) or ``"plan"`` (the minimum-time plan the
        MPC tracks: the band is the feedback's alone). ``None`` (the default):
        :func:`~mdfms_ctrl.control.tuning.lqg_reference`, ZVD where its move is within
        :data:`~mdfms_ctrl.control.tuning.REFERENCE_ROBUSTNESS_BUDGET` of the machine's
        vibration-free limit.
    model_law
        The torque law of the controller's linear models (design model, filter, reference):
        ``"vf"`` (the V/f line: torque follows the slip at once) or ``"dq"`` (the induction
        machine's flux dynamics linearised at standstill, :func:`~mdfms_ctrl.model.plant.linear_model`).
        ``None`` (the default): :func:`flux_model_law`.
    mpc_solver
        The QP solver in the MPCs' loop (:attr:`~mdfms_ctrl.control.mpc.MPCSettings.solver`):
        ``"daqp"`` (the default: the dual active-set solver, exact, its working set carried
        between samples) or ``"osqp"`` (ADMM); the C export vendors the same solver. On the
        1.25 Hz arm of ``designs/machines`` 20 % soft
        OSQP stopped at its iteration bound on 63 of 1779 steps, DAQP on none (docs/deploy.md).
    """

    distance: float = 0.2
    v_max: float = 0.15
    a_max: float = 2.0
    profile: str = "trapezoid"
    j_max: float = 40.0
    dt: float | None = None
    design_modes: int | None = None
    plant_modes: int = 6
    lqg_modes: int = 1
    reference_modes: int = 6
    tip_tolerance: float | None = None
    settle_time: float | None = None
    tip_bound: float | None = None
    model_bank: tuple[float, ...] | None = None
    robust_band: float | None = None
    payload_bank: tuple[float, ...] = ()
    mpc_horizon: float | None = None
    compute_delay: int = 0
    strain_roll_off: float | None = None
    latency: str = "model"
    lqg_reference: str | None = None
    mpc_solver: str = "daqp"
    model_law: str | None = None

    def __post_init__(self) -> None:
        def number(name: str, unit: str, **bounds: Any) -> None:
            object.__setattr__(self, name, check_number(name, getattr(self, name), unit, **bounds))

        if self.latency not in LATENCY_CLOCKS:
            raise ParameterError(f"latency = {self.latency!r} is not one of "
                                 + ", ".join(f'"{c}"' for c in LATENCY_CLOCKS))
        if self.lqg_reference not in (None, *LQG_REFERENCES):
            raise ParameterError(f"lqg_reference = {self.lqg_reference!r} is not one of "
                                 + ", ".join(f'"{r}"' for r in LQG_REFERENCES))
        if self.model_law not in (None, *MODEL_LAWS):
            raise ParameterError(f"model_law = {self.model_law!r} is not one of "
                                 + ", ".join(f'"{r}"' for r in MODEL_LAWS))
        if self.mpc_solver not in MPC_SOLVERS:
            raise ParameterError(f"mpc_solver = {self.mpc_solver!r} is not one of "
                                 + ", ".join(f'"{r}"' for r in MPC_SOLVERS))
        if self.profile not in ("trapezoid", "s-curve"):
            raise ParameterError(f'profile = {self.profile!r} is not one of "trapezoid", "s-curve"')
        number("distance", "m")
        if self.distance == 0:
            raise ParameterError("distance = 0 m: a move needs a non-zero distance")
        number("v_max", "m/s", low=0, low_open=True)
        number("a_max", "m/s^2", low=0, low_open=True)
        number("j_max", "m/s^3", low=0, low_open=True)
        if self.dt is not None:
            number("dt", "s", low=MIN_SAMPLE_TIME, high=0.1)
        for name in ("design_modes", "plant_modes", "lqg_modes", "reference_modes"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, check_integer(name, getattr(self, name), low=1,
                                                             high=30))
        if self.tip_bound is not None:
            number("tip_bound", "m", low=0, low_open=True)
        if self.settle_time is not None:
            number("settle_time", "s", low=0, high=600)
        if self.robust_band is not None:
            number("robust_band", "(fraction)", low=0, high=0.6)
        if self.mpc_horizon is not None:
            number("mpc_horizon", "s", low=0, low_open=True, high=5.0)
        object.__setattr__(self, "compute_delay", check_integer(
            "compute_delay", self.compute_delay, low=0, high=100, unit="samples"))
        if self.strain_roll_off is not None:
            number("strain_roll_off", "Hz", low=0)
        if self.dt is not None:
            self._check_sampled()
        try:
            masses = tuple(check_number("payload_bank entry", m, "kg", low=0, high=100)
                           for m in self.payload_bank)
        except TypeError:
            raise ParameterError(f"payload_bank = {self.payload_bank!r} is not a sequence of "
                                 "masses in kg") from None
        object.__setattr__(self, "payload_bank", masses)
        if self.tip_tolerance is not None:
            number("tip_tolerance", "m", low=0, low_open=True)
        if self.model_bank is not None:
            self._check_bank(self.model_bank)

    def _check_bank(self, given: Any) -> None:
        """Validate ``model_bank`` (it holds 0; distinct errors in (-0.9, 3))."""
        try:
            bank = tuple(check_number("model_bank entry", e) for e in given)
        except TypeError:
            raise ParameterError(f"model_bank = {given!r} is not a sequence of "
                                 "first-mode frequency errors") from None
        object.__setattr__(self, "model_bank", bank)
        if 0.0 not in bank or len(set(bank)) != len(bank) or not all(-0.9 < e < 3 for e in bank):
            raise ParameterError(
                f"model_bank = {list(bank)} must hold 0 and distinct first-mode frequency errors "
                "in (-0.9, 3) (fractions: -0.3 is 30 % low)")

    @classmethod
    def for_design(cls, design: Design, **fields: Any) -> MoveSpec:
        """A spec of the design's own move: its ``[move]`` section's ``distance``, ``v_max`` and
        ``a_max`` where it states them (the spec's defaults otherwise), ``fields`` over them."""
        move = design.move
        stated = {name: value for name, value in (("distance", move.distance),
                                                  ("v_max", move.v_max), ("a_max", move.a_max))
                  if value is not None}
        return cls(**{**stated, **fields})

    def _check_sampled(self) -> None:
        """The checks that need the sample time: the MPC's horizon in samples, the roll-off below
        the Nyquist frequency."""
        assert self.dt is not None
        samples = MPC_STRIDE_SAMPLES if self.mpc_horizon is None else round(self.mpc_horizon / self.dt)
        if not MPC_STRIDE_SAMPLES <= samples <= MAX_HORIZON_SAMPLES:
            raise ParameterError(
                f"mpc_horizon = {self.mpc_horizon:g} s is {samples} samples at dt = {self.dt:g} s: "
                f"allowed {MPC_STRIDE_SAMPLES} to {MAX_HORIZON_SAMPLES} samples "
                f"({MPC_STRIDE_SAMPLES * self.dt:g} to {MAX_HORIZON_SAMPLES * self.dt:g} s; "
                "--horizon)")
        if self.strain_roll_off is not None and self.strain_roll_off >= 0.5 / self.dt:
            raise ParameterError(
                f"strain_roll_off = {self.strain_roll_off:g} Hz is not below the Nyquist "
                f"frequency {0.5 / self.dt:g} Hz of dt = {self.dt:g} s: allowed 0 (none) to "
                f"{0.5 / self.dt:g} Hz (--roll-off)")

    def for_controller(self, name: str, design: Design) -> MoveSpec:
        """This spec with the fields left ``None`` taken from ``design`` and controller ``name``,
        each by its rule (:mod:`~mdfms_ctrl.control.tuning`, docs/controllers.md): the sample time
        (:func:`default_sample_time`), the band (:func:`move_band`), the tip bound
        (:func:`~mdfms_ctrl.control.tuning.tip_bound`), the MPC's horizon
        (:data:`~mdfms_ctrl.control.tuning.HORIZON_PERIODS` first-mode periods), the strain roll-off
        (:func:`default_roll_off`) and the simulated time after the move
        (:func:`~mdfms_ctrl.control.tuning.settle_time`). Every controller is designed from the spec
        this returns (:func:`~mdfms_ctrl.control.controllers.make_controller`), and its
        :class:`ControllerSetup` keeps it."""
        spec = self
        if spec.dt is None and name == "robust-plan":
            rigid = rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
            spec = replace(spec, dt=robust_plan_sample_time(design, rigid,
                                                            shortest=MIN_SAMPLE_TIME))
        if spec.dt is None:
            spec = replace(spec, dt=default_sample_time(name, design, a_max=spec.a_max,
                                                        plant_modes=spec.plant_modes))
        if spec.design_modes is None:
            spec = replace(spec, design_modes=design_modes(
                design, spec.a_max, Tolerances().tip, plant_modes=spec.plant_modes))
        if spec.robust_band is None:
            spec = replace(spec, robust_band=move_band(design, spec))
        if spec.model_bank is None:
            spec = replace(spec, model_bank=bank_for_band(spec.robust_band))
        if spec.tip_bound is None:
            spec = replace(spec, tip_bound=tip_bound(design).value)
        if spec.settle_time is None:
            spec = replace(spec, settle_time=settle_time(design))
        if spec.mpc_horizon is None:
            samples = round(HORIZON_PERIODS * arm_scales(design).period / spec.sample_time)
            samples = min(MAX_HORIZON_SAMPLES, max(MPC_STRIDE_SAMPLES, samples))
            spec = replace(spec, mpc_horizon=round(samples * spec.sample_time, 12))
        if spec.strain_roll_off is None:
            spec = replace(spec, strain_roll_off=default_roll_off(name, design, spec))
        if spec.model_law is None:
            spec = replace(spec, model_law=flux_model_law(name, design))
        spec._check_sampled()
        spec.check_stroke(design)
        spec.check_drive(design)
        return spec

    @property
    def sample_time(self) -> float:
        """``dt``, which a spec for a controller has (:meth:`for_controller`)."""
        if self.dt is None:
            raise ParameterError("the spec has no sample time yet: MoveSpec.for_controller(name, "
                                 "design) gives it the controller's own")
        return self.dt

    @property
    def roll_off(self) -> float | None:
        """The strain roll-off's cutoff the feedback designs use, Hz (``None``: none; a spec for a
        controller has it from :meth:`for_controller`)."""
        return self.strain_roll_off or None

    @property
    def linear_law(self) -> str:
        """The torque law the controller's linear models are built on: ``model_law``, ``"vf"``
        where the spec states none (a spec for a controller has it from :meth:`for_controller`,
        by :func:`flux_model_law`)."""
        return self.model_law or "vf"

    def check_drive(self, design: Design) -> None:
        """Refuse a move the drive cannot make, with the number that fails and what to change:
        a speed past the slider's at ``drive.max_frequency`` (synchronous, no slip: an upper
        bound), an acceleration past the supply frequency's ramp ``drive.max_frequency_rate``
        or past the motor's breakdown torque against the carried inertia and the friction
        (seed Eqs. 22-25, 32, 38; docs/model.md, section 3)."""
        c = drive_constants(design, "two-way")
        per_hz = 2 * math.pi / c.pole_pairs * c.transmission_ratio  # slider m/s per supply Hz
        top = design.drive.max_frequency * per_hz
        if self.v_max > top:
            raise ParameterError(
                f"v_max = {self.v_max:g} m/s is past the slider speed the drive reaches: "
                f"drive.max_frequency = {design.drive.max_frequency:g} Hz turns the motor at "
                f"{60 * top / (2 * math.pi * c.transmission_ratio):.0f} rpm, {top:.3g} m/s at the "
                f"slider; allowed v_max <= {top:.3g} m/s (or a faster drive or a longer lead)")
        ramp = design.drive.max_frequency_rate * per_hz
        if self.a_max > ramp:
            raise ParameterError(
                f"a_max = {self.a_max:g} m/s^2 needs the supply frequency to ramp at "
                f"{self.a_max / per_hz:.4g} Hz/s, past drive.max_frequency_rate = "
                f"{design.drive.max_frequency_rate:g} Hz/s; allowed a_max <= {ramp:.3g} m/s^2")
        torque = c.shaft_inertia * self.a_max / c.transmission_ratio + c.load_torque
        if torque > c.breakdown_torque:
            most = (c.breakdown_torque - c.load_torque) * c.transmission_ratio / c.shaft_inertia
            raise ParameterError(
                f"a_max = {self.a_max:g} m/s^2 needs {torque:.3g} N m at the motor shaft (the "
                f"carried inertia and the friction), past its breakdown torque "
                f"{c.breakdown_torque:.3g} N m; allowed a_max <= {most:.3g} m/s^2 (or a larger "
                "motor)")

    def check_stroke(self, design: Design) -> None:
        """Refuse a move longer than the screw's stroke (the slider starts at one end)."""
        stroke = design.screw.length
        if abs(self.distance) > stroke:
            raise ParameterError(
                f"distance = {self.distance:g} m is beyond the screw's stroke screw.length = "
                f"{stroke:g} m: allowed 0 < |distance| <= {stroke:g} m")

DEFAULT_BAND = 0.3
"""The first-mode error (fraction) a move covers when neither the spec nor the design states one."""

def move_band(design: Design, spec: MoveSpec) -> float:
    """The first-mode error (fraction, +/-) the move must cover: the spec's ``robust_band``, else
    the design's ``model.first_mode_uncertainty``, else :data:`DEFAULT_BAND`."""
    if spec.robust_band is not None:
        return spec.robust_band
    return design.model.first_mode_uncertainty or DEFAULT_BAND

def bank_for_band(band: float) -> tuple[float, ...]:
    """The adaptive MPC's first-mode errors over ``+/- band``: :data:`MODEL_BANK` scaled by ``band
    / DEFAULT_BAND`` (the same members, the same spacing in shares of the band; the seed, +/-30 %:
    :data:`MODEL_BANK` itself). A band of 0 is the single nominal model."""
    if band == 0:
        return (0.0,)
    return tuple(round(e * band / DEFAULT_BAND, 12) for e in MODEL_BANK)

def default_roll_off(name: str, design: Design, spec: MoveSpec) -> float:
    """The strain roll-off's cutoff (Hz; 0 for none) a controller takes when the spec states none.

    The MPC bank (``mpc-bank``, and ``mpc`` when it is the bank), with a delay or without:
    :data:`~mdfms_ctrl.control.tuning.BANK_ROLL_OFF_RATIO` times ``sqrt(f1 f2)`` (the seed: 5 Hz).
    Without it the bank's members are linearly unstable on arms damped 0.5 % (spectral radius up
    to 1.0046, the arm's higher modes fed back); at 6 Hz a member is unstable on arms 24 % softer
    than its own; at 5 Hz every member is stable within 25 % of its own arm at 0.5, 1 and 3 %
    damping (docs/notes, note 14). Not the LQG's: it slows the soft arms there.

    Every feedback design on a lightly damped arm
    (:func:`~mdfms_ctrl.control.tuning.lightly_damped`, damping 0.5 % or less): the bank's corner,
    the arm's higher modes barely decaying by themselves (the undamped seed: 5 Hz).

    The MPCs designed on the induction machine's flux dynamics (:func:`flux_model_law`): the
    bank's corner too. The rotor flux's lag, like a computation delay, turns the higher modes'
    spillover: without the roll-off the seed's re-planner on the dq plant rang on after the move
    (never settled); with it, 1.575 s.

    The other feedback designs with a computation delay:
    :data:`~mdfms_ctrl.control.tuning.DELAY_ROLL_OFF_RATIO` times ``sqrt(f1 f2)`` (the seed: 6 Hz,
    where the one-sample-delayed loop is linearly stable at 0.5 % damping over -30..+30 %, not at
    8 Hz or without). None otherwise.
    """
    bank = name == "mpc-bank" or (name == "mpc" and not design.model.first_mode_uncertainty)
    on_flux = name in ("mpc", "mpc-replan") and flux_model_law(name, design) == "dq"
    if bank or on_flux or (name in FEEDBACK_CONTROLLERS and lightly_damped(design)):
        return roll_off_corner(design, BANK_ROLL_OFF_RATIO)
    if spec.compute_delay and name in FEEDBACK_CONTROLLERS:
        return roll_off_corner(design, DELAY_ROLL_OFF_RATIO)
    return 0.0

def plan_move(spec: MoveSpec) -> Move:
    """The unshaped reference move of a spec."""
    if spec.profile == "trapezoid":
        return trapezoidal_move(spec.distance, spec.v_max, spec.a_max)
    return s_curve_move(spec.distance, spec.v_max, spec.a_max, spec.j_max)

def design_model(design: Design, spec: MoveSpec) -> CoupledModel:
    """The controller's design model: ``design_modes`` modes, two-way coupling, the spec's
    ``model_law`` (``vf`` where it states none)."""
    modes = spec.design_modes
    if modes is None:  # the rule for_controller takes it by
        modes = design_modes(design, spec.a_max, Tolerances().tip, plant_modes=spec.plant_modes)
    return build_model(design, modes=modes, coupling="two-way",
                       torque_law=spec.linear_law)


def flux_model_law(name: str, design: Design) -> str:
    """The torque law of controller ``name``'s linear models on ``design``: ``dq`` where the plant
    is the induction machine (``model.torque_law = "dq"``) under the flux-holding inverter and
    the controller is one of :data:`FLUX_MODEL_CONTROLLERS`, else ``vf``.

    Under the flux inverter the torque lags the slip through the rotor flux (``L_sigma / R_R``,
    21 ms on the seed motor, against the 2.5 ms the V/f line's drive takes): the plans, filters,
    references and arm estimates made on the V/f line left the seed's bank 68 % over its
    Kloss-plant time, its re-planner 35 % and its plan 4 %; on the machine's linearised flux
    dynamics, 1.0, 1.0 and 1.2 % (docs/controllers.md, "On the dq plant"). ``robust-plan``'s
    band too: planned on the V/f line and inverted through the machine, four of its arms over
    +/-30 % were left 0.107-0.120 mm; on the flux dynamics, with the fluxes at rest at the plan's
    end, every arm settles at 2.053 s within 0.09 mm. The shapers stay on the V/f line, as every
    controller does under the plain V/f inverter, whose flux at standstill (the boost's) the
    linearisation there does not hold through a move (there the open-loop plans' commands are
    corrected on the machine instead: :func:`~mdfms_ctrl.control.planned.played_command`)."""
    if design.model.torque_law != "dq" or (design.drive.inverter or "flux") != "flux":
        return "vf"
    return "dq" if name in FLUX_MODEL_CONTROLLERS else "vf"

def plant_for(design: Design, spec: MoveSpec) -> CoupledModel:
    """The simulated plant: ``plant_modes`` modes, two-way coupling, the Kloss law or, where the
    design says ``model.torque_law = "dq"``, the induction machine's flux dynamics."""
    return build_model(design, modes=spec.plant_modes, coupling="two-way",
                       torque_law=plant_law(design))


def plant_law(design: Design) -> str:
    """The simulated plant's torque law: ``dq`` where the design says so, else ``kloss``."""
    return "dq" if design.model.torque_law == "dq" else "kloss"


def plain_vf_plant(design: Design) -> bool:
    """Whether the simulated plant is the induction machine (``model.torque_law = "dq"``) under
    the plain V/f inverter (``drive.inverter = "vf"``): there the controllers' commands are
    corrected on the machine (:func:`~mdfms_ctrl.control.planned.played_command`), and the
    feedback controllers expect the machine's own response to them."""
    return design.model.torque_law == "dq" and (design.drive.inverter or "flux") == "vf"


def move_ignores(key: str, value: str = "") -> str | None:
    """Why a simulated move ignores the design key ``key`` set to ``value`` (``None``: it does
    not): :data:`IGNORED_BY_MOVES`, but for ``model.torque_law`` set to the laws the simulated
    plant runs on (``kloss``, ``dq``)."""
    if key == "model.torque_law" and value.strip().strip("'\"") in ("kloss", "dq"):
        return None
    return IGNORED_BY_MOVES.get(key)

@dataclass
class ControllerSetup:
    """A controller ready to run, and what it was built from (``spec``: the move spec with every
    default taken, :meth:`MoveSpec.for_controller`)."""

    name: str
    controller: Controller
    move: Move
    spec: MoveSpec | None = None
    shaper: Shaper | None = None
    lqg: LQGDesign | None = None
    ei_tolerance: float | None = None
    plan: MovePlan | None = None

    @property
    def planned_duration(self) -> float:
        """Duration of the planned (possibly shaped) move, s."""
        return self.move.duration

def scale_first_mode(design: Design, error: float) -> Design:
    """The design with its arm's frequencies scaled by ``1 + error`` (Young's modulus by its square)."""
    error = check_number("frequency error", error, "(fraction)", low=-0.9, high=3, low_open=True,
                         high_open=True)
    return design.replace(**{"arm.youngs_modulus": design.arm.youngs_modulus * (1 + error) ** 2})

def with_spec(spec: MoveSpec, **changes: Any) -> MoveSpec:
    """A copy of a spec with changes (validated)."""
    return replace(spec, **changes)
