"""Design files: the plant's physical parameters and model settings, loaded and validated.

A design is a TOML file in SI units with the sections ``[arm]``, ``[slider]``, ``[screw]``,
``[motor]``, ``[drive]`` and ``[model]`` (docs/design-files.md lists every key). The seed plant
(Liu et al. 2015, Section 3) is embedded in the package and is what :func:`load_design` returns
when no file is given.

Every value is checked on load: its type, that it is finite, that it lies in its allowed range, and
the relations between keys (rated speed below synchronous speed, critical slip below one). A value
outside the range that looks like a unit slip (a Young's modulus of 197 means GPa was typed) says
so. Every failure raises :class:`~mdfms_ctrl.errors.ParameterError` with one line naming the key,
the value with its unit and the allowed range.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import numbers
import os
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from ..checks import read_user_text
from ..errors import ParameterError

__all__ = [
    "OPTIONAL_SECTIONS",
    "ArmParameters",
    "Design",
    "DriveParameters",
    "ModelSettings",
    "MotorParameters",
    "MoveParameters",
    "ScrewParameters",
    "SliderParameters",
    "apply_overrides",
    "describe_keys",
    "design_from_mapping",
    "design_to_mapping",
    "design_to_toml",
    "first_mode_estimate_hz",
    "load_design",
    "seed_design",
]


# --------------------------------------------------------------------------------------------
# Key specifications: unit, range and documentation live beside each field.
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class KeySpec:
    """What a design key accepts: its type, unit, allowed range or choices, and its meaning."""

    kind: type
    unit: str
    doc: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    choices: tuple[str, ...] = ()
    below_hint: str = ""
    above_hint: str = ""
    optional: bool = False

    def range_text(self) -> str:
        """The allowed range in interval notation, with the unit."""
        if self.choices:
            return "one of " + ", ".join(f'"{c}"' for c in self.choices)
        lo = "-inf" if self.low is None else _fmt(self.low)
        hi = "inf" if self.high is None else _fmt(self.high)
        left = "(" if self.low_open or self.low is None else "["
        right = ")" if self.high_open or self.high is None else "]"
        unit = f" {self.unit}" if self.unit != "-" else ""
        return f"{left}{lo}, {hi}{right}{unit}"


def _fmt(x: float) -> str:
    """A compact number: integers as integers, others in %g."""
    if isinstance(x, int) or (isinstance(x, float) and x.is_integer() and abs(x) < 1e6):
        return str(int(x))
    return f"{x:g}"


def _key(kind: type, unit: str, doc: str, **spec: Any) -> Any:
    return field(metadata={"spec": KeySpec(kind=kind, unit=unit, doc=doc, **spec)})


def _optional_key(kind: type, unit: str, doc: str, **spec: Any) -> Any:
    spec_value = KeySpec(kind=kind, unit=unit, doc=doc, optional=True, **spec)
    return field(default=None, metadata={"spec": spec_value})


_MM = "it looks like millimetres were typed: give metres"
_G = "it looks like grams were typed: give kilograms"
_GPA = "it looks like GPa were typed: give pascals (197 GPa = 197e9)"
_GCC = "it looks like g/cm^3 were typed: give kg/m^3 (7.85 g/cm^3 = 7850)"
_KW = "it looks like kW were typed: give watts (2.2 kW = 2200)"


# --------------------------------------------------------------------------------------------
# The sections.
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ArmParameters:
    """The flexible arm: an Euler-Bernoulli strip clamped on the slider, end effector at its tip."""

    length: float = _key(float, "m", "arm length (seed L)", low=0, high=20, low_open=True,
                         above_hint=_MM)
    width: float = _key(float, "m", "cross-section width (seed b)", low=0, high=2, low_open=True,
                        above_hint=_MM)
    thickness: float = _key(float, "m", "cross-section thickness in the bending direction (seed h)",
                            low=0, high=0.5, low_open=True, above_hint=_MM)
    youngs_modulus: float = _key(float, "Pa", "Young's modulus (seed E)", low=1e8, high=1e13,
                                 below_hint=_GPA)
    density: float = _key(float, "kg/m^3", "mass density (seed rho)", low=100, high=25000,
                          below_hint=_GCC)
    tip_mass: float = _key(float, "kg", "end-effector point mass at the tip (seed m_t)", low=0,
                           high=100, above_hint=_G)
    max_tip_deflection: float | None = _optional_key(
        float, "m", "the largest tip deflection the planners and MPCs may plan (a clearance or a "
        "strength the user knows); absent: the arm's strength (docs/controllers.md)", low=0,
        high=5, low_open=True, above_hint=_MM)

    @property
    def area(self) -> float:
        """Cross-section area A = b h, in m^2."""
        return self.width * self.thickness

    @property
    def second_moment(self) -> float:
        """Second moment of area I = b h^3 / 12 (seed, after Eq. 3), in m^4."""
        return self.width * self.thickness**3 / 12.0

    @property
    def mass(self) -> float:
        """Mass of the arm rho A L, in kg."""
        return self.density * self.area * self.length


@dataclass(frozen=True)
class SliderParameters:
    """The ball screw's slider, which carries the arm."""

    mass: float = _key(float, "kg", "slider mass (seed m_s)", low=0, high=1000, low_open=True,
                       above_hint=_G)
    friction: float = _key(float, "-", "slideway friction coefficient (seed mu, Eq. 35)", low=0,
                           high=1, high_open=True)


@dataclass(frozen=True)
class ScrewParameters:
    """The ball screw: its inertia (seed Eq. 23), friction (Eq. 36), efficiency and transmission."""

    diameter: float = _key(float, "m", "screw diameter (seed D)", low=0, high=0.5, low_open=True,
                           above_hint=_MM)
    length: float = _key(float, "m", "screw length, the slider's stroke (seed L_b)", low=0, high=20,
                         low_open=True, above_hint=_MM)
    density: float = _key(float, "kg/m^3", "screw mass density (seed rho_b)", low=100, high=25000,
                          below_hint=_GCC)
    friction: float = _key(float, "-", "ball-screw pair friction coefficient (seed mu0, Eq. 36)",
                           low=0, high=1, high_open=True)
    efficiency: float = _key(float, "-", "energy transmission efficiency (seed eta_t, Eq. 37)",
                             low=0, high=1, low_open=True)
    transmission: str = _key(str, "-", '"seed": y = (D/2) phi (seed Eq. 19); "lead": '
                             "y = lead/(2 pi) phi", choices=("seed", "lead"))
    lead: float | None = _optional_key(float, "m", "slider travel per screw revolution; required "
                                       'when transmission = "lead"', low=0, high=0.2,
                                       low_open=True, above_hint=_MM)

    @property
    def ratio(self) -> float:
        """Slider travel per radian of motor angle, dy/dphi, in m/rad."""
        if self.transmission == "seed":
            return self.diameter / 2.0
        assert self.lead is not None  # guaranteed by validation
        return self.lead / (2.0 * math.pi)


@dataclass(frozen=True)
class MotorParameters:
    """The three-phase induction motor (seed Section 2.2)."""

    pole_pairs: int = _key(int, "-", "pole pairs (seed p)", low=1, high=12)
    rated_power: float = _key(float, "W", "rated mechanical power (seed P_N)", low=10, high=1e7,
                              below_hint=_KW)
    rated_speed_rpm: float = _key(float, "rpm", "rated speed (seed n_N)", low=0, high=1e5,
                                  low_open=True)
    rated_frequency: float = _key(float, "Hz", "rated supply frequency", low=1, high=1000)
    overload_factor: float = _key(float, "-", "breakdown over rated torque M_max/M_N "
                                  "(seed lambda_m)", low=1, high=10, low_open=True)
    rotor_inertia: float = _key(float, "kg m^2", "rotor inertia (seed J_R)", low=0, high=100,
                                low_open=True)
    rated_voltage: float | None = _optional_key(
        float, "V", "rated line-to-line voltage, rms (the dq law's currents; absent: 400 V)",
        low=1, high=20000)
    stator_resistance: float | None = _optional_key(
        float, "ohm", "Gamma-circuit stator resistance R_s (the dq law; absent: estimated, "
        "docs/model.md)", low=0, high=1e4, low_open=True)
    rotor_resistance: float | None = _optional_key(
        float, "ohm", "Gamma-circuit rotor resistance R_R (the dq law; absent: from the Kloss "
        "curve)", low=0, high=1e4, low_open=True)
    leakage_inductance: float | None = _optional_key(
        float, "H", "Gamma-circuit leakage inductance L_sigma (the dq law; absent: from the "
        "breakdown torque)", low=0, high=100, low_open=True)
    magnetizing_inductance: float | None = _optional_key(
        float, "H", "Gamma-circuit magnetising inductance L_M (the dq law; absent: estimated, "
        "docs/model.md)", low=0, high=1000, low_open=True)


@dataclass(frozen=True)
class DriveParameters:
    """The V/f inverter's limits on the supply frequency it applies."""

    max_frequency: float = _key(float, "Hz", "largest supply frequency (either direction)", low=0,
                                high=1000, low_open=True)
    max_frequency_rate: float = _key(float, "Hz/s", "largest rate of change of supply frequency",
                                     low=0, high=1e5, low_open=True)
    inverter: str | None = _optional_key(
        str, "-", 'the inverter the dq law is fed by: "flux" (stator flux held at its rated '
        'value) or "vf" (U = U_N f / f_N + boost); absent: "flux"', choices=("flux", "vf"))
    boost: float | None = _optional_key(
        float, "V", 'the "vf" inverter\'s voltage at zero frequency, line-to-line rms (absent: the '
        "magnetising current's IR drop)", low=0, high=20000)


@dataclass(frozen=True)
class ModelSettings:
    """How the plant is modelled (not physical data)."""

    modes: int = _key(int, "-", "number of assumed modes of the arm (seed Eq. 2)", low=1, high=30)
    coupling: str = _key(str, "-", '"two-way": full Lagrangian; "one-way": the seed\'s model',
                         choices=("two-way", "one-way"))
    torque_law: str = _key(str, "-", '"vf": constant V/f (LTI); "seed": Eq. 33 with Eq. 40; '
                           '"kloss": full Kloss curve (Eq. 32) on the V/f drive; "dq": the '
                           "induction machine's flux dynamics (the simulated plant's, "
                           "docs/model.md)", choices=("vf", "seed", "kloss", "dq"))
    damping_ratio: float = _key(float, "-", "modal damping ratio of every arm mode", low=0, high=1,
                                high_open=True)
    mode_damping: tuple[float, ...] | None = _optional_key(
        tuple, "-", "per-mode damping ratios of the lowest modes, e.g. [0.012, 0.008] (an "
        "identified design, docs/identification.md); the modes past the list keep damping_ratio",
        low=0, high=1, high_open=True)
    first_mode_uncertainty: float | None = _optional_key(
        float, "-", "how far the arm's first-mode frequency may be from the model's, a fraction "
        "(0.3: +/-30 %); above 0, `mpc` estimates the arm during the move and re-plans "
        "(mpc-replan, docs/notes, note 13)", low=0, high=0.6)

    def damping(self, modes: int) -> tuple[float, ...]:
        """The damping ratio of each of the lowest ``modes`` arm modes."""
        given = self.mode_damping or ()
        return tuple(given[i] if i < len(given) else self.damping_ratio for i in range(modes))


@dataclass(frozen=True)
class MoveParameters:
    """The move the machine is made for (an optional section: the commands' defaults for
    ``--distance``, ``--vmax`` and ``--amax``, the report's move)."""

    distance: float | None = _optional_key(float, "m", "the machine's move, its travel", low=-20,
                                           high=20, above_hint=_MM)
    v_max: float | None = _optional_key(float, "m/s", "the move's speed limit", low=0, high=20,
                                        low_open=True)
    a_max: float | None = _optional_key(float, "m/s^2", "the move's acceleration limit", low=0,
                                        high=1000, low_open=True)


@dataclass(frozen=True)
class Design:
    """A complete plant design: the physical parameters, the model settings and (optional) the
    move the machine is made for."""

    arm: ArmParameters
    slider: SliderParameters
    screw: ScrewParameters
    motor: MotorParameters
    drive: DriveParameters
    model: ModelSettings
    move: MoveParameters = MoveParameters()

    def replace(self, **changes: Any) -> Design:
        """A copy with ``"section.key": value`` changes applied and validated."""
        return apply_overrides(self, changes.items())


_SECTIONS: dict[str, type] = {
    "arm": ArmParameters,
    "slider": SliderParameters,
    "screw": ScrewParameters,
    "motor": MotorParameters,
    "drive": DriveParameters,
    "model": ModelSettings,
    "move": MoveParameters,
}
OPTIONAL_SECTIONS = ("move",)
"""Sections a design may leave out (all their keys optional)."""


def describe_keys() -> list[tuple[str, KeySpec]]:
    """Every design key as ``("section.key", spec)``, in file order (for docs and help)."""
    rows = []
    for section, cls in _SECTIONS.items():
        for f in dataclasses.fields(cls):
            rows.append((f"{section}.{f.name}", f.metadata["spec"]))
    return rows


# --------------------------------------------------------------------------------------------
# Checking values.
# --------------------------------------------------------------------------------------------


def _closest(name: str, options: Iterable[str]) -> str:
    match = difflib.get_close_matches(name, list(options), n=1, cutoff=0.6)
    return f"; did you mean {match[0]!r}?" if match else ""


def _check_value(key: str, value: Any, spec: KeySpec) -> Any:
    unit = "" if spec.unit == "-" else f" {spec.unit}"
    if spec.kind is tuple:
        if not isinstance(value, list | tuple) or not 1 <= len(value) <= 30:
            raise ParameterError(
                f"{key} = {value!r:.60} has the wrong type: expected a list of 1 to 30 numbers, "
                f"each in {spec.range_text()}")
        item = dataclasses.replace(spec, kind=float)
        return tuple(_check_value(f"{key}[{i}]", v, item) for i, v in enumerate(value))
    if spec.kind is str:
        if not isinstance(value, str):
            raise ParameterError(
                f"{key} = {value!r} has the wrong type: expected text, {spec.range_text()}"
            )
        if value not in spec.choices:
            raise ParameterError(
                f"{key} = {value!r} is not allowed: expected {spec.range_text()}"
                + _closest(value, spec.choices)
            )
        return value
    if isinstance(value, bool) or not isinstance(value, numbers.Real):  # numpy scalars are Real
        expected = "an integer" if spec.kind is int else "a number"
        raise ParameterError(
            f"{key} = {value!r} has the wrong type: expected {expected} in {spec.range_text()}"
        )
    try:
        number = float(value)
    except OverflowError:
        digits = int(value.bit_length() * math.log10(2)) + 1
        raise ParameterError(f"{key} = an integer of about {digits} digits is too large for a "
                             f"number{unit and ' in' + unit}: allowed {spec.range_text()}") from None
    if not math.isfinite(number):
        raise ParameterError(f"{key} = {value}{unit} is not finite: allowed {spec.range_text()}")
    if spec.kind is int:
        if number != int(number):
            raise ParameterError(
                f"{key} = {value}{unit} is not an integer: allowed integers in {spec.range_text()}"
            )
        value = int(number)
    else:
        value = number
    too_low = spec.low is not None and (value < spec.low or (spec.low_open and value == spec.low))
    too_high = spec.high is not None and (
        value > spec.high or (spec.high_open and value == spec.high)
    )
    if too_low or too_high:
        hint = spec.below_hint if too_low else spec.above_hint
        hint = "; " + hint if hint and value > 0 else ""
        raise ParameterError(
            f"{key} = {_fmt(value)}{unit} is outside the allowed range {spec.range_text()}{hint}"
        )
    return value


def _section_fields(section: str, values: Mapping[str, Any]) -> dict[str, dataclasses.Field]:
    """The section's fields, after checking that ``values`` names only its keys."""
    if section not in _SECTIONS:
        raise ParameterError(
            f"[{section}] is not a design section; sections: "
            + ", ".join(_SECTIONS)
            + _closest(section, _SECTIONS)
        )
    fields = {f.name: f for f in dataclasses.fields(_SECTIONS[section])}
    for name in values:
        if name not in fields:
            raise ParameterError(
                f"{section}.{name} is not a design key; keys of [{section}]: "
                + ", ".join(fields)
                + _closest(name, fields)
            )
    return fields


def _build_section(section: str, values: Mapping[str, Any]) -> Any:
    cls = _SECTIONS[section]
    fields = _section_fields(section, values)
    checked: dict[str, Any] = {}
    for name, f in fields.items():
        spec: KeySpec = f.metadata["spec"]
        key = f"{section}.{name}"
        if name not in values:
            if spec.optional:
                checked[name] = None
                continue
            raise ParameterError(
                f"{key} is missing ({spec.unit}, allowed {spec.range_text()}); "
                "every key is listed in docs/design-files.md"
            )
        checked[name] = _check_value(key, values[name], spec)
    return cls(**checked)


MIN_RATED_SLIP = 1e-3
"""The smallest rated slip ``1 - n_N / n_sync`` accepted (0.1 %): closer to synchronous speed the
motor's torque gradient (seed Eq. 34) is beyond any real machine's."""

MIN_FIRST_MODE_HZ = 0.05
"""The lowest first arm mode accepted, Hz: a 20 s period, already beyond what a drive can shape
(a ZVD shaper would add 20 s to every move)."""

MAX_SLIDER_TO_ARM = 100.0
"""The heaviest slider accepted, in multiples of the arm and end effector it carries: heavier, the
arm no longer matters to the drive, and the value was most likely typed in grams."""


def first_mode_estimate_hz(arm: ArmParameters) -> float:
    """Rayleigh's estimate of the clamped arm's first natural frequency, Hz (docs/design-files.md).

    ``f1 = sqrt(3 E I / (L^3 (m_t + 33/140 rho A L))) / (2 pi)``: the static tip stiffness with the
    end effector and the arm's effective mass; 1.5 % above the exact root without a tip mass
    (1.8751^2 / (2 pi L^2) sqrt(E I / (rho A))), 1 % with the seed's. For validation only.
    """
    stiffness = 3.0 * arm.youngs_modulus * arm.second_moment / arm.length**3
    return math.sqrt(stiffness / (arm.tip_mass + 33.0 / 140.0 * arm.mass)) / (2.0 * math.pi)


def _check_arm(arm: ArmParameters) -> None:
    """The arm's section, mass and first mode must be representable and within reach of a drive."""
    section = "arm.width and arm.thickness"
    if not (arm.area > 0 and arm.second_moment > 0 and arm.mass > 0):
        raise ParameterError(
            f"{section} = {arm.width:g} m and {arm.thickness:g} m give a cross-section (area "
            f"{arm.area:.3g} m^2, second moment {arm.second_moment:.3g} m^4) that underflows to "
            "zero: give them in metres, e.g. width = 0.08 and thickness = 0.002")
    if arm.length**3 == 0:
        raise ParameterError(
            f"arm.length = {arm.length:g} m underflows in the arm's stiffness (L^3 = 0): give it "
            "in metres, e.g. 0.8")
    f1 = first_mode_estimate_hz(arm)
    if not f1 >= MIN_FIRST_MODE_HZ:
        raise ParameterError(
            f"arm.thickness = {arm.thickness:g} m (with arm.length = {arm.length:g} m, width "
            f"{arm.width:g} m, E = {arm.youngs_modulus:g} Pa, tip mass {arm.tip_mass:g} kg) puts "
            f"the arm's first mode at {f1:.3g} Hz, below the allowed {MIN_FIRST_MODE_HZ:g} Hz: no "
            "drive can shape a move around it (is the thickness in metres?)")


def _check_relations(design: Design) -> None:
    """Checks that involve more than one key."""
    screw, motor, arm = design.screw, design.motor, design.arm
    move = design.move
    if move.distance is not None and not 0 < abs(move.distance) <= screw.length:
        raise ParameterError(
            f"move.distance = {move.distance:g} m is not a move within the screw's stroke: allowed "
            f"0 < |distance| <= screw.length = {screw.length:g} m")
    if screw.transmission == "lead" and screw.lead is None:
        raise ParameterError(
            'screw.lead is missing: transmission = "lead" needs lead in m per revolution, '
            "allowed (0, 0.2] m"
        )
    if screw.transmission == "seed" and screw.lead is not None:
        raise ParameterError(
            f'screw.lead = {_fmt(screw.lead)} m is given but screw.transmission = "seed" '
            '(y = D/2 phi) ignores it: set screw.transmission = "lead" or remove lead'
        )
    synchronous_rpm = 60.0 * motor.rated_frequency / motor.pole_pairs
    if motor.rated_speed_rpm >= synchronous_rpm:
        raise ParameterError(
            f"motor.rated_speed_rpm = {_fmt(motor.rated_speed_rpm)} rpm is at or above the "
            f"synchronous speed 60 f/p = {_fmt(synchronous_rpm)} rpm of pole_pairs = "
            f"{motor.pole_pairs} at rated_frequency = {_fmt(motor.rated_frequency)} Hz; allowed "
            f"(0, {_fmt(synchronous_rpm)}) rpm (a 1430 rpm, 50 Hz motor has pole_pairs = 2)"
        )
    rated_slip = 1.0 - motor.rated_speed_rpm / synchronous_rpm
    if rated_slip < MIN_RATED_SLIP:
        raise ParameterError(
            f"motor.rated_speed_rpm = {motor.rated_speed_rpm:.10g} rpm is within a hair of the "
            f"synchronous speed {_fmt(synchronous_rpm)} rpm (rated slip {rated_slip:.3g}); allowed "
            f"(0, {synchronous_rpm * (1 - MIN_RATED_SLIP):.6g}] rpm, a rated slip of at least "
            f"{MIN_RATED_SLIP:g} (induction motors have 0.5-10 %)")
    lam = motor.overload_factor
    critical_slip = rated_slip * (lam + math.sqrt(lam * lam - 1.0))  # seed Eq. 34
    if critical_slip >= 1.0:
        largest_lambda = 0.5 * (1.0 / rated_slip + rated_slip)
        raise ParameterError(
            f"motor.overload_factor = {_fmt(lam)} gives a critical slip s_m = {critical_slip:.3g} "
            f">= 1 (seed Eq. 34 with rated slip {rated_slip:.3g}); allowed (1, "
            f"{largest_lambda:.3g}) for this rated speed"
        )
    _check_arm(arm)
    if arm.tip_mass > 20.0 * arm.mass:
        raise ParameterError(
            f"arm.tip_mass = {_fmt(arm.tip_mass)} kg is more than 20 times the arm's own mass "
            f"({arm.mass:.3g} kg); allowed [0, {20 * arm.mass:.3g}] kg; {_G}"
        )
    carried = arm.mass + arm.tip_mass
    if design.slider.mass > MAX_SLIDER_TO_ARM * carried:
        raise ParameterError(
            f"slider.mass = {_fmt(design.slider.mass)} kg is more than {MAX_SLIDER_TO_ARM:g} times "
            f"the arm and end effector it carries ({carried:.3g} kg); allowed (0, "
            f"{MAX_SLIDER_TO_ARM * carried:.3g}] kg; {_G}")
    if design.drive.max_frequency < motor.rated_frequency / 10:
        raise ParameterError(
            f"drive.max_frequency = {_fmt(design.drive.max_frequency)} Hz is below a tenth of "
            f"motor.rated_frequency = {_fmt(motor.rated_frequency)} Hz; allowed "
            f"[{_fmt(motor.rated_frequency / 10)}, 1000] Hz"
        )


# --------------------------------------------------------------------------------------------
# Loading, overriding, writing.
# --------------------------------------------------------------------------------------------


def design_from_mapping(data: Mapping[str, Any]) -> Design:
    """Validate a nested mapping ``{section: {key: value}}`` and build a :class:`Design`.

    Raises
    ------
    ParameterError
        On an unknown section or key, a missing key, a wrong type, a non-finite value, a value
        outside its range or an inconsistent combination of values.
    """
    for section in data:
        _section_fields(section, {})
        if not isinstance(data[section], Mapping):
            raise ParameterError(f"{section} must be a table [{section}], not {data[section]!r}")
    for section in _SECTIONS:
        if section not in data and section not in OPTIONAL_SECTIONS:
            raise ParameterError(
                f"[{section}] is missing; a design has the sections " + ", ".join(_SECTIONS)
                + " (" + ", ".join(OPTIONAL_SECTIONS) + " optional)")
    design = Design(**{s: _build_section(s, data.get(s, {})) for s in _SECTIONS})
    _check_relations(design)
    return design


def design_to_mapping(design: Design) -> dict[str, dict[str, Any]]:
    """The design as ``{section: {key: value}}`` (optional keys left out when unset)."""
    out: dict[str, dict[str, Any]] = {}
    for section in _SECTIONS:
        values = dataclasses.asdict(getattr(design, section))
        stated = {k: v for k, v in values.items() if v is not None}
        if stated or section not in OPTIONAL_SECTIONS:
            out[section] = stated
    return out


MAX_DESIGN_FILE_BYTES = 1_000_000
"""A design file is a page of TOML; anything larger than a megabyte is not one (``/dev/zero``)."""


def _read_toml(text: str, source: str) -> dict[str, Any]:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{source} is not valid TOML: {exc}") from None
    except RecursionError:
        raise ParameterError(f"{source} is not a design file: its TOML is nested too deeply"
                             ) from None
    except ValueError as exc:  # an integer of more than 4300 digits, which Python will not read
        raise ParameterError(f"{source} is not a design file: it holds a number too long to "
                             f"read ({str(exc).split(':')[0]})") from None


def _read_design_text(path: str | Path) -> str:
    """The text of a design file: at most a megabyte of UTF-8 (a byte-order mark is accepted)."""
    return read_user_text(path, option="--design", max_bytes=MAX_DESIGN_FILE_BYTES,
                          kind="a TOML design file", too_large="docs/design-files.md")


def seed_design() -> Design:
    """The seed paper's Section 3 plant (the embedded default, also ``designs/seed.toml``)."""
    text = resources.files("mdfms_ctrl").joinpath("data/seed.toml").read_text(encoding="utf-8")
    return design_from_mapping(_read_toml(text, "embedded seed design"))


def load_design(path: str | Path | None = None, overrides: Iterable[str] = ()) -> Design:
    """Load a design file (or the embedded seed plant) and apply ``section.key=value`` overrides.

    Parameters
    ----------
    path
        A TOML design file; ``None`` for the embedded seed plant.
    overrides
        Strings ``"section.key=value"``; the value is read as a TOML value (``197e9``, ``"lead"``)
        and, if it is not one, as plain text (``one-way``).

    Raises
    ------
    ParameterError
        If the file cannot be read or any value is invalid.
    """
    overrides = [overrides] if isinstance(overrides, str) else list(overrides)
    if not all(isinstance(o, str) for o in overrides):
        raise ParameterError(f"overrides = {overrides!r} must be a list of 'section.key=value' "
                             "strings")
    if path is not None and not isinstance(path, str | os.PathLike):
        raise ParameterError(f"--design {path!r} is not a file name")
    if path is None:
        text, source = (
            resources.files("mdfms_ctrl").joinpath("data/seed.toml").read_text(encoding="utf-8"),
            "embedded seed design",
        )
    else:
        text, source = _read_design_text(path), str(path)
    data = _read_toml(text, source)
    for section, values in parse_overrides(overrides).items():
        target = data.setdefault(section, {})
        if isinstance(target, dict):
            target.update(values)
    return design_from_mapping(data)


def design_to_toml(design: Design, *, header: Sequence[str] = (),
                   notes: Mapping[str, str] | None = None) -> str:
    """The design as a design file: ``header`` lines as a leading comment block and a comment
    after any ``section.key`` in ``notes`` (where its value came from). Loads back to ``design``."""
    notes = notes or {}
    lines = [f"# {line}".rstrip() for line in header]
    for section, values in design_to_mapping(design).items():
        lines += ["", f"[{section}]"]
        for key, value in values.items():
            text = (f'"{value}"' if isinstance(value, str)
                    else "[" + ", ".join(repr(float(v)) for v in value) + "]"
                    if isinstance(value, tuple | list) else repr(value))
            note = notes.get(f"{section}.{key}")
            lines.append(f"{key} = {text}" + (f"  # {note}" if note else ""))
    return "\n".join(lines) + "\n"


def parse_overrides(overrides: Iterable[str]) -> dict[str, dict[str, Any]]:
    """Parse ``"section.key=value"`` strings into ``{section: {key: value}}``."""
    out: dict[str, dict[str, Any]] = {}
    for item in overrides:
        name, sep, raw = item.partition("=")
        section, dot, key = name.strip().partition(".")
        if not sep or not dot or not section or not key:
            raise ParameterError(
                f"--set {item!r} is not of the form section.key=value (for example "
                "arm.tip_mass=0.02)"
            )
        out.setdefault(section, {})[key] = _parse_value(raw.strip())
    return out


def _parse_value(raw: str) -> Any:
    try:
        return tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        lowered = raw.lower()
        if lowered in {"nan", "+nan", "-nan"}:
            return math.nan
        if lowered in {"inf", "+inf", "infinity"}:
            return math.inf
        if lowered in {"-inf", "-infinity"}:
            return -math.inf
        return raw


def apply_overrides(design: Design, changes: Iterable[tuple[str, Any]] | Iterable[str]) -> Design:
    """A validated copy of ``design`` with changes applied.

    ``changes`` holds either ``"section.key=value"`` strings or ``("section.key", value)`` pairs.
    Each changed key is checked as on load, then the relations between keys; the rest of the
    design was checked when it was made (a tenth of the time of building it again: the
    re-planner's estimator makes dozens of arms per estimate).
    """
    data: dict[str, dict[str, Any]] = {}
    for change in changes:
        if isinstance(change, str):
            for section, values in parse_overrides([change]).items():
                data.setdefault(section, {}).update(values)
            continue
        name, value = change
        section, dot, key = name.partition(".")
        if not dot:
            raise ParameterError(f"{name!r} is not of the form section.key")
        data.setdefault(section, {})[key] = value
    sections = {}
    for section, values in data.items():
        fields = _section_fields(section, values)
        checked = {name: _check_value(f"{section}.{name}", value, fields[name].metadata["spec"])
                   for name, value in values.items()}
        sections[section] = dataclasses.replace(getattr(design, section), **checked)
    changed = dataclasses.replace(design, **sections)
    _check_relations(changed)
    return changed
