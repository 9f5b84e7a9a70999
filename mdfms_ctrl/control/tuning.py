"""The rules the controllers' defaults follow: each from the design and the move, none from one rig.

A default that only one machine justifies (a sample time in milliseconds, a roll-off corner in Hz,
a tip bound in millimetres) is wrong on the next machine. Every default a controller takes when the
move spec leaves it ``None`` (:meth:`~mdfms_ctrl.control.spec.MoveSpec.for_controller`) is one of
the rules below, stated on the arm's own time and length scales:

- **time**: the first-mode period ``T1 = 1/f1`` of the design model (two modes, two-way coupling,
  ``vf`` law, at rest) and the second mode ``f2``;
- **length**: the arm's length ``L`` and thickness ``h``, and its root strain.

Each rule's factor is the one the seed's tuned value had on the seed's scales, so the seed's
results are those of before (tests/test_golden.py), and the same factor holds on every machine
of ``designs/machines`` (tests/test_machines.py). docs/controllers.md lists every constant that
used to be a number and its rule.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

from ..errors import ParameterError
from ..model.parameters import Design
from ..model.plant import build_model, coupled_modes

__all__ = [
    "ALIAS_CLEARANCE",
    "ALLOWABLE_ROOT_STRAIN",
    "BANK_ROLL_OFF_RATIO",
    "DELAY_ROLL_OFF_RATIO",
    "EI_SETTLING_SHARE",
    "EI_SMALLEST",
    "EI_STANDARD_TOLERANCE",
    "EXCITATION_PER_STEP",
    "FEEDBACK_SAMPLES_PER_PERIOD",
    "HORIZON_PERIODS",
    "LIGHT_DAMPING",
    "LQG_REFERENCES",
    "MIN_SETTLE_TIME",
    "MODEL_SHARE",
    "OPEN_LOOP_SAMPLES_PER_PERIOD",
    "PRIOR_DAMPING_FLOOR",
    "PRIOR_MASS_SHIFT",
    "PRIOR_TOLERANCES",
    "REFERENCE_ROBUSTNESS_BUDGET",
    "REPLAN_PERIODS",
    "ROBUST_PLAN_SAMPLES",
    "ROUNDED_UP_STEPS",
    "SAMPLE_TIME_STEPS",
    "SETTLE_PERIODS",
    "ArmScales",
    "EstimatorPriors",
    "TipBound",
    "alias",
    "arm_scales",
    "design_modes",
    "ei_tolerance",
    "estimator_priors",
    "lightly_damped",
    "lqg_reference",
    "nice_ceil",
    "nice_floor",
    "plant_frequencies",
    "quasi_static_tip",
    "replan_times",
    "robust_plan_sample_time",
    "roll_off_corner",
    "sample_time",
    "settle_time",
    "strain_per_tip",
    "tip_bound",
    "tip_equivalent_mass",
]

SAMPLE_TIME_STEPS = (1.0, 1.25, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0)
"""The numbers (times a power of ten) a default sample time is rounded down to
(:func:`nice_floor`): neighbours at most 4/3 apart, so a rule's samples per period are kept
within a third. With 1, 2, 2.5 and 5 alone the rounding lost up to half of the step: the 1.5 Hz
arm's ``T1 / 80`` of 9.99 ms became 5 ms and the stiff 8 Hz arm's 1.53 ms 1 ms, half as many
samples again as the rule asks for, in every plan and every MPC step."""

ROUNDED_UP_STEPS = (1.0, 2.0, 2.5, 5.0)
"""The numbers (times a power of ten) ``robust-plan``'s sample time is rounded up to
(:func:`nice_ceil`): the coarser series, since the rounding up is there to keep the band's
programs, whose cost grows with the cube of their samples, under :data:`ROBUST_PLAN_SAMPLES`."""

OPEN_LOOP_SAMPLES_PER_PERIOD = 40
"""Samples per first-mode period of the open-loop commands (shapers, ``mpc-plan``,
``robust-plan``): a shaper's impulse times rounded to the sample are then within 1/80 of a period
(the seed: 10 ms)."""

FEEDBACK_SAMPLES_PER_PERIOD = 80
"""Samples per first-mode period of the feedback designs (LQR, LQG, the MPCs): twice the open-loop
rate, so the arm's third and fourth modes (about 18 and 35 times ``f1`` on a clamped strip) stay
below the Nyquist frequency with a margin for arms 20 % stiffer (the seed: 5 ms; at 10 ms the LQG
loses stability on arms 20 % off, docs/controllers.md)."""

HORIZON_PERIODS = 1.155
"""The MPC's prediction horizon in first-mode periods: long enough to see one whole period of the
first mode and the end of the move's last ramp (the seed: 0.5 s, 100 samples at 5 ms)."""

BANK_ROLL_OFF_RATIO = 0.86
"""The MPC bank's strain roll-off corner over ``sqrt(f1 f2)``, the geometric middle between the
one mode its filters model and the first one they leave out (the seed: 5 Hz; every member stable
within 25 % of its own arm at 0.5-3 % damping there, not at 6 Hz, docs/notes, note 14)."""

DELAY_ROLL_OFF_RATIO = 1.03
"""The strain roll-off corner over ``sqrt(f1 f2)`` of the feedback designs with a computation delay
(the seed: 6 Hz; the one-sample-delayed loop stable over +/-30 % at 0.5 % damping there)."""

SETTLE_PERIODS = 8
"""Simulated time after the planned move, in first-mode periods (at least :data:`MIN_SETTLE_TIME`):
the residual window (2 s) and room for a slow arm's last periods to decay."""

MIN_SETTLE_TIME = 3.5
"""The shortest simulated time after the planned move, s: the 2 s residual window of
:mod:`~mdfms_ctrl.model.metrics` and 1.5 s for the settling before it."""

ALLOWABLE_ROOT_STRAIN = 5e-4
"""The root bending strain the arm may see when the design states no tip bound: half the endurance
strain of structural steel (about 200 MPa / 200 GPa) and a third of aluminium's (95 MPa / 70 GPa),
a fatigue-safe level for the millions of cycles of a production axis."""

LIGHT_DAMPING = 0.005
"""At or below this damping ratio (of the design's lowest modes) an arm is lightly damped: its
modes the feedback's one-mode filter leaves out barely decay by themselves, so every feedback design
sees the strain through the MPC bank's roll-off (without it the bank's members are linearly unstable
on arms damped 0.5 %; docs/notes, note 14) and samples fast enough that none of them folds into the
loop's band (:func:`sample_time`)."""

ALIAS_CLEARANCE = 2.0
"""On a lightly damped arm no mode of the simulated plant may alias below this many roll-off
corners: an undamped mode folded onto the first is never damped (the seed's sixth mode, 196 Hz,
folds to 4 Hz at 5 ms)."""

MODEL_SHARE = 0.2
"""The design model keeps every mode whose quasi-static tip deflection under ``a_max`` exceeds
this share of the settling tolerance (and at least two: the first, and the one its truncation
lands on): the share the machine's robust limit bounds the modes by (:mod:`~mdfms_ctrl.control
.limits`). The seed's third mode is 0.11 of it (two modes); the 1.25 Hz arm's of
``designs/machines`` 0.21 (three: with two, its plans left 0.19 mm of the first mode)."""

EXCITATION_PER_STEP = 150.0
"""Quasi-static first-mode tip deflection under ``a_max``, in settling tolerances, up to which the
open-loop commands take :data:`OPEN_LOOP_SAMPLES_PER_PERIOD` samples a period (the seed's arm: 140);
a more excited arm takes a proportionally shorter step, so that the step's share of the residual
(the drive slewing each step, a shaper's impulses on the samples) stays the seed's."""

EI_STANDARD_TOLERANCE = 0.05
"""The EI family's standard tolerable residual ``V``, a fraction of the unshaped residual
(Singhose, Seering and Singer 1994)."""

EI_SMALLEST = 1e-4
"""The smallest EI ``V``: the EI shapers' impulses are the ZVD family's to four digits below it
(an arm whose unshaped move leaves 0.5 m of vibration for a 0.1 mm tolerance)."""

EI_SETTLING_SHARE = 0.5
"""The share of the settling tolerance the EI shapers' residual may take at the design frequency:
the other half is for the modes and the drive dynamics the shaper does not model."""


REPLAN_PERIODS = {"first": 0.1154, "every": 0.1154, "last": 1.847, "latency": 0.3463,
                  "max_latency": 1.385, "stretch": 0.09235, "pad": 0.03463, "tip_grace": 0.2309,
                  "rebase": 0.05772, "resolve": 0.1847}
"""The re-planner's times (:class:`~mdfms_ctrl.control.replanning.ReplanSettings`) in first-mode
periods: its estimates see the arm through its first mode, and the move's rest the re-plans change
lasts a few periods (the seed, 0.433 s: the first estimate at 50 ms, then every 50 ms to 0.8 s, a
re-plan given 0.15 s, its rebase 25 ms before it takes effect; their reasons in the class's
docstring). :func:`replan_times` rounds them to three significant digits."""


@dataclass(frozen=True)
class ArmScales:
    """The arm's time scales on the design model: its two lowest coupled modes, Hz."""

    first_mode: float
    second_mode: float

    @property
    def period(self) -> float:
        """The first-mode period ``T1 = 1/f1``, s."""
        return 1.0 / self.first_mode

    @property
    def mode_middle(self) -> float:
        """``sqrt(f1 f2)``, Hz: the geometric middle between the first and second modes."""
        return math.sqrt(self.first_mode * self.second_mode)


@functools.lru_cache(maxsize=64)
def arm_scales(design: Design) -> ArmScales:
    """The design model's two lowest modes at rest (two modes, two-way coupling, ``vf`` law)."""
    modes = coupled_modes(build_model(design, modes=2, coupling="two-way", torque_law="vf"), 0.0)
    return ArmScales(first_mode=modes[0][0], second_mode=modes[1][0])


def nice_floor(value: float) -> float:
    """The largest of :data:`SAMPLE_TIME_STEPS` times a power of ten not above ``value`` (> 0)."""
    exponent = math.floor(math.log10(value))
    for step in reversed(SAMPLE_TIME_STEPS):
        candidate = step * 10.0**exponent
        if candidate <= value * (1 + 1e-12):
            return candidate
    return 10.0**exponent  # pragma: no cover - 1 x 10^exponent is always <= value


def nice_ceil(value: float) -> float:
    """The smallest of :data:`ROUNDED_UP_STEPS` times a power of ten not below ``value`` (> 0)."""
    exponent = math.floor(math.log10(value))
    for step in (*ROUNDED_UP_STEPS, 10.0):
        candidate = step * 10.0**exponent
        if candidate >= value * (1 - 1e-12):
            return candidate
    return 10.0 ** (exponent + 1)  # pragma: no cover - 10 x 10^exponent is always above


ROBUST_PLAN_SAMPLES = 400
"""The most samples ``robust-plan``'s plan is given over the rigid minimum and one first-mode
period (its programs hold every arm of the band: their cost grows with the cube of the samples):
on a stiff arm far faster than its move, its step is the move's over this, not the first mode's
(the seed: 1.84 s over 400 is 4.6 ms, under the feedback rule's 5 ms)."""


def robust_plan_sample_time(design: Design, rigid_minimum: float, *, shortest: float) -> float:
    """``robust-plan``'s default sample time, s: the feedback rule's (:func:`sample_time`), or the
    rigid minimum and a first-mode period over :data:`ROBUST_PLAN_SAMPLES` rounded up
    (:func:`nice_ceil`) where that is longer."""
    spread = nice_ceil((rigid_minimum + arm_scales(design).period) / ROBUST_PLAN_SAMPLES)
    return max(sample_time(True, design, shortest=shortest), min(0.1, spread))


def lightly_damped(design: Design) -> bool:
    """Whether the design's lowest arm modes are damped :data:`LIGHT_DAMPING` or less."""
    return min(design.model.damping(2)) <= LIGHT_DAMPING


@functools.lru_cache(maxsize=64)
def plant_frequencies(design: Design, modes: int) -> tuple[float, ...]:
    """The simulated plant's arm modes at rest, Hz (``modes`` modes, two-way, ``vf`` law)."""
    model = build_model(design, modes=modes, coupling="two-way", torque_law="vf")
    return tuple(f for f, _ in coupled_modes(model, 0.0))


def alias(frequency: float, dt: float) -> float:
    """Where a sampled ``frequency`` (Hz) appears at sample time ``dt``: within ``[0, 1/(2 dt)]``."""
    rate = 1.0 / dt
    return abs(frequency - round(frequency / rate) * rate)


def quasi_static_tip(design: Design, a_max: float, modes: int = 6) -> tuple[float, ...]:
    """Each mode's quasi-static tip deflection under the slider acceleration ``a_max``, m:
    ``|t_i g_i| a_max / w_i^2`` (docs/model.md, section 4: the mode's static response to a
    constant ``y''``, through its tip gain)."""
    model = build_model(design, modes=modes, coupling="two-way", torque_law="vf")
    return tuple(abs(float(t) * float(g)) * a_max / float(w) ** 2
                 for t, g, w in zip(model.tip_gain, model.modal_coupling, model.arm_frequencies,
                                    strict=True))


def design_modes(design: Design, a_max: float, tolerance: float, *, plant_modes: int = 6) -> int:
    """The modes of the controllers' design model: those whose quasi-static tip deflection under
    ``a_max`` exceeds :data:`MODEL_SHARE` of ``tolerance``, at least two."""
    static = quasi_static_tip(design, a_max, plant_modes)
    return max(2, 1 + max(i for i, q in enumerate(static) if q > MODEL_SHARE * tolerance or i == 0))


def sample_time(feedback: bool, design: Design, *, shortest: float, plant_modes: int = 6,
                excitation: float = 0.0) -> float:
    """The controller's default sample time, s: ``T1`` over :data:`FEEDBACK_SAMPLES_PER_PERIOD`
    (feedback) or :data:`OPEN_LOOP_SAMPLES_PER_PERIOD` (open loop), rounded down to a nice number
    (:func:`nice_floor`) and not below ``shortest``. The open loop's ``T1 / 40`` shrinks by
    ``EXCITATION_PER_STEP / excitation`` where the move excites the first mode more than
    :data:`EXCITATION_PER_STEP` tolerances (``excitation``: its quasi-static tip deflection over
    the tolerance). On a lightly damped arm
    (:func:`lightly_damped`) the feedback's is the next nice one down until no mode of the
    ``plant_modes``-mode plant aliases below :data:`ALIAS_CLEARANCE` roll-off corners."""
    per_period = FEEDBACK_SAMPLES_PER_PERIOD if feedback else OPEN_LOOP_SAMPLES_PER_PERIOD
    step = arm_scales(design).period / per_period
    if not feedback and excitation > EXCITATION_PER_STEP:
        step *= EXCITATION_PER_STEP / excitation
    dt = max(shortest, min(0.1, nice_floor(step)))
    if feedback and lightly_damped(design):
        band = ALIAS_CLEARANCE * roll_off_corner(design, BANK_ROLL_OFF_RATIO)
        while dt > shortest and any(alias(f, dt) < band
                                    for f in plant_frequencies(design, plant_modes)[1:]):
            dt = max(shortest, nice_floor(dt * (1 - 1e-9)))
    return dt


def replan_times(design: Design) -> dict[str, float]:
    """The re-planner's times on ``design``, s: :data:`REPLAN_PERIODS` first-mode periods each,
    to three significant digits."""
    period = arm_scales(design).period
    return {name: float(f"{share * period:.3g}") for name, share in REPLAN_PERIODS.items()}


def roll_off_corner(design: Design, ratio: float) -> float:
    """A strain roll-off corner, Hz: ``ratio * sqrt(f1 f2)`` to two significant digits."""
    corner = ratio * arm_scales(design).mode_middle
    return float(f"{corner:.2g}")


def settle_time(design: Design) -> float:
    """Simulated time after the planned move, s: :data:`SETTLE_PERIODS` first-mode periods, at
    least :data:`MIN_SETTLE_TIME`."""
    return max(MIN_SETTLE_TIME, SETTLE_PERIODS * arm_scales(design).period)


@dataclass(frozen=True)
class TipBound:
    """The tip deflection bound of the planners and MPCs, and where it comes from."""

    value: float
    source: str

    def describe(self) -> str:
        """One line: the bound in mm and its source."""
        return f"tip bound {self.value * 1e3:.3g} mm ({self.source})"


def tip_bound(design: Design) -> TipBound:
    """The tip bound of a design: ``arm.max_tip_deflection`` when the design states one, else the
    arm's strength.

    The strength rule bounds the root strain at :data:`ALLOWABLE_ROOT_STRAIN`. The move bends the
    arm by its own inertia, a load spread along it: for a uniform load the root strain is
    ``2 h delta / L^2`` for a tip deflection ``delta`` (Euler-Bernoulli cantilever; a tip load
    gives 1.5, so the uniform load is the safer of the two), hence
    ``delta_max = eps L^2 / (2 h)``, capped at ``L/10`` (small deflections, the beam model's
    range).
    """
    arm = design.arm
    if arm.max_tip_deflection is not None:
        return TipBound(arm.max_tip_deflection, "stated by the design: arm.max_tip_deflection")
    strength = ALLOWABLE_ROOT_STRAIN / strain_per_tip(design)
    if strength > arm.length / 10:
        return TipBound(arm.length / 10, "a tenth of the arm's length, the small-deflection "
                        "range of the beam model; the design states no arm.max_tip_deflection")
    return TipBound(strength, f"the arm's strength: root strain {ALLOWABLE_ROOT_STRAIN:g}; the "
                    "design states no arm.max_tip_deflection")


def strain_per_tip(design: Design) -> float:
    """Root strain per metre of tip deflection under a load spread along the arm, 1/m:
    ``2 h / L^2`` (Euler-Bernoulli cantilever under a uniform load; a tip load gives ``1.5 h /
    L^2``). The move bends the arm by its own inertia, a load spread along it."""
    return 2.0 * design.arm.thickness / design.arm.length**2


def tip_equivalent_mass(design: Design) -> float:
    """The end effector plus the arm's first-mode mass seen at the tip, kg: ``m_t + 33/140 m_arm``
    (Rayleigh's cantilever with the static tip-load shape; the first mode's frequency moves by
    ``-dm / (2 m_eq)`` for an end-effector change ``dm``)."""
    arm = design.arm
    return arm.tip_mass + 33.0 / 140.0 * arm.density * arm.area * arm.length


PRIOR_TOLERANCES = 1.6
"""Settling tolerances of tip deflection whose root strain (:func:`strain_per_tip`) one prior
standard deviation of the re-planner's estimator is worth per sample (the seed: 1 microstrain).
The priors hold the first estimates (a few samples, three parameters) near the design; a record
whose strain departs from the design's by more than this for a tenth of a second outweighs them."""

PRIOR_MASS_SHIFT = 0.1743
"""The end-effector prior's standard deviation: the mass change that moves the first mode by this
share of the first-mode band the estimator searches (``dm = 2 m_eq share band``,
:func:`tip_equivalent_mass`; the seed: 0.04 kg over +/-40 %). An arm stated more uncertain is
allowed a less certain end effector."""

PRIOR_DAMPING_FLOOR = 0.01
"""The damping prior's standard deviation: the design's damping ratio, at least this (1 %: the
spread of clamped strips' damping; the seed, 1 % damped: 0.01)."""


@dataclass(frozen=True)
class EstimatorPriors:
    """The re-planner's estimator priors and their weight (:func:`estimator_priors`)."""

    strain: float
    """Root strain (-) of output error one prior standard deviation is worth per sample."""
    zeta: float
    """Standard deviation of the damping ratio."""
    mass: float
    """Standard deviation of the end-effector mass, kg."""
    mass_limit: float
    """The heaviest end effector the fit may try, kg: ten times the end effector and the arm."""


def estimator_priors(design: Design, band: float, tolerance: float) -> EstimatorPriors:
    """The estimator's priors on ``design`` searching first-mode errors ``+/- band`` for a
    settling ``tolerance`` (m): :data:`PRIOR_TOLERANCES`, :data:`PRIOR_MASS_SHIFT` and
    :data:`PRIOR_DAMPING_FLOOR`, each scaled to the arm."""
    if not (band > 0 and tolerance > 0):
        raise ParameterError(f"band {band} and tolerance {tolerance} m must be > 0")
    arm = design.arm
    zeta = float(design.model.damping(1)[0])
    return EstimatorPriors(
        strain=PRIOR_TOLERANCES * tolerance * strain_per_tip(design),
        zeta=max(zeta, PRIOR_DAMPING_FLOOR),
        mass=2.0 * tip_equivalent_mass(design) * PRIOR_MASS_SHIFT * band,
        mass_limit=10.0 * (arm.tip_mass + arm.density * arm.area * arm.length))


LQG_REFERENCES = ("zvd", "plan")
"""The moves the LQR and LQG may track (:attr:`~mdfms_ctrl.control.spec.MoveSpec.lqg_reference`)."""

REFERENCE_ROBUSTNESS_BUDGET = 0.25
"""How far past the machine's vibration-free limit the LQG's reference may end for its own
robustness: the ZVD-shaped reference lasts one first-mode period longer than the move
(insensitive by itself to about +/-15 % of first-mode error), the minimum-time plan ends at the
limit (the feedback alone then holds the band). A quarter is the toolbox's target for the LQG
(docs/controllers.md)."""


def lqg_reference(zvd_move_time: float, vibration_free_limit: float) -> str:
    """The reference the LQR and LQG track when the spec states none: ``"zvd"`` where the
    ZVD-shaped move of ``zvd_move_time`` ends within :data:`REFERENCE_ROBUSTNESS_BUDGET` of the
    machine's ``vibration_free_limit`` (the seed: 1.902 s against 1.532 s, 24 %), else
    ``"plan"`` (a 1.25 Hz arm's 3.27 s against 2.50 s, 31 %)."""
    if zvd_move_time <= (1 + REFERENCE_ROBUSTNESS_BUDGET) * vibration_free_limit:
        return "zvd"
    return "plan"

def ei_tolerance(settling_tolerance: float, unshaped_residual: float) -> float:
    """The EI family's ``V``: :data:`EI_STANDARD_TOLERANCE`, or less where the standard one would
    leave more than :data:`EI_SETTLING_SHARE` of the settling tolerance ringing: ``V = share *
    tolerance / residual`` (the residual of the unshaped move), not below :data:`EI_SMALLEST`."""
    if not (settling_tolerance > 0 and unshaped_residual > 0):
        raise ParameterError(f"settling tolerance {settling_tolerance} m and unshaped residual "
                             f"{unshaped_residual} m must be > 0")
    needed = EI_SETTLING_SHARE * settling_tolerance / unshaped_residual
    return float(min(EI_STANDARD_TOLERANCE, max(EI_SMALLEST, needed)))
