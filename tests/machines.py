"""The machine family's random draws: designs from the ranges the family spans (a seeded
generator, for tests/test_machines.py).

Ranges: arm 0.3-1.5 m of steel (200 GPa, 7850 kg/m^3) or aluminium (70 GPa, 2700 kg/m^3), 20-80 mm
wide, its thickness (0.5 mm to L/50) chosen for a first mode of 1-12 Hz (log-uniform, by
Rayleigh's estimate);
end effector 0-1 kg; slider 0.3-5 kg; the seed's screw law or a lead of 5-25 mm; motor 0.25-5 kW
(rotor inertia in proportion to the seed motor's 0.0054 kg m^2 per 2.2 kW, rated speed 1370-1450
rpm, breakdown 1.8-2.3 times rated); damping 0-3 %; a move of 0.1-1 m within a screw 0.2 m
longer, at a speed the drive reaches at 40-80 % of its rated frequency and an acceleration of
1-4 m/s^2, the rigid-body move at most 3 s. Every draw loads and its drive can make its move, or
it is drawn again (a move the machine cannot make is the loader's to refuse, not a family
member).
"""

from __future__ import annotations

import math

import numpy as np

import mdfms_ctrl as mc
from mdfms_ctrl.errors import ParameterError
from mdfms_ctrl.model.parameters import design_from_mapping, design_to_mapping

MATERIALS = {"steel": (200e9, 7850.0), "aluminium": (70e9, 2700.0)}
MAX_MOVE_TIME = 3.0
"""A draw's rigid-body move lasts at most this long, s (the family's longest: 2.6 s)."""


def random_machine(rng: np.random.Generator) -> mc.Design:
    """One machine of the family's ranges (module docstring)."""
    data = design_to_mapping(mc.seed_design())
    data["arm"].pop("max_tip_deflection")  # the seed's stated bound: a draw's is its strength's
    seed = design_from_mapping(data)
    while True:
        modulus, density = MATERIALS[("steel", "aluminium")[int(rng.integers(2))]]
        length = rng.uniform(0.3, 1.5)
        width = rng.uniform(0.02, 0.08)
        tip = rng.uniform(0.0, 1.0)
        target = math.exp(rng.uniform(math.log(1.0), math.log(12.0)))
        # Rayleigh: f = sqrt(3 E I / L^3 / (m_t + 33/140 rho b h L)) / (2 pi), solved for h
        thickness = _thickness(target, length, width, modulus, density, tip)
        if not 5e-4 <= thickness <= length / 50:  # a strip, not a bar
            continue
        lead = None if rng.uniform() < 0.25 else rng.uniform(0.005, 0.025)
        power = math.exp(rng.uniform(math.log(250.0), math.log(5000.0)))
        distance = rng.uniform(0.1, 1.0)
        changes = {
            "arm.length": length, "arm.width": width, "arm.thickness": thickness,
            "arm.youngs_modulus": modulus, "arm.density": density, "arm.tip_mass": tip,
            "slider.mass": rng.uniform(0.3, 5.0), "screw.length": distance + 0.2,
            "screw.transmission": "seed" if lead is None else "lead",
            "motor.rated_power": power, "motor.rotor_inertia": 0.0054 * power / 2200.0,
            "motor.rated_speed_rpm": rng.uniform(1370.0, 1450.0),
            "motor.overload_factor": rng.uniform(1.8, 2.3),
            "model.damping_ratio": rng.uniform(0.0, 0.03), "move.distance": distance}
        if lead is not None:
            changes["screw.lead"] = lead
        try:
            design = seed.replace(**changes)
            ratio = design.screw.ratio  # slider m per motor rad
            synchronous = 2 * math.pi * design.motor.rated_frequency / design.motor.pole_pairs
            v_max = rng.uniform(0.4, 0.8) * synchronous * ratio
            design = design.replace(**{"move.v_max": round(v_max, 4),
                                       "move.a_max": round(rng.uniform(1.0, 4.0), 3)})
            spec = mc.MoveSpec.for_design(design)
            spec.check_drive(design)  # a move the drive can make
            if rigid_time(spec) > MAX_MOVE_TIME:
                continue
            return design
        except ParameterError:
            continue


def _thickness(frequency: float, length: float, width: float, modulus: float, density: float,
               tip: float) -> float:
    """The thickness whose Rayleigh first mode is ``frequency`` (bisection: it rises with h)."""
    def first(h: float) -> float:
        inertia = width * h**3 / 12
        mass = tip + 33 / 140 * density * width * h * length
        return math.sqrt(3 * modulus * inertia / length**3 / mass) / (2 * math.pi)

    low, high = 1e-4, 0.05
    for _ in range(60):
        middle = math.sqrt(low * high)
        low, high = (middle, high) if first(middle) < frequency else (low, middle)
    return math.sqrt(low * high)


def run_controller(design_map: dict, controller: str) -> dict:
    """One controller on a machine's own move (the design as a mapping, so that a worker process
    can take it): its settling, planned duration, sample time, shaper duration, the limits it broke,
    and for ``robust-plan`` the settling on the arms at its band's edges and half-way."""
    from mdfms_ctrl.control.controllers import broken_limits
    from mdfms_ctrl.model.parameters import design_from_mapping
    from mdfms_ctrl.threads import single_threaded_blas

    design = design_from_mapping(design_map)
    spec = mc.MoveSpec.for_design(design)
    out: dict = {"controller": controller}
    with single_threaded_blas():
        try:
            setup = mc.make_controller(controller, design, spec)
            result = mc.simulate_move(setup, design, spec)
        except mc.MdfmsError as exc:  # a controller that cannot meet its target says so
            return {**out, "error": f"{type(exc).__name__}: {exc}"}
        assert setup.spec is not None and setup.spec.tip_bound is not None
        out.update(settling=result.metrics.settling_time, planned=setup.planned_duration,
                   dt=setup.spec.dt, rigid=rigid_time(setup.spec),
                   shaper=None if setup.shaper is None else setup.shaper.duration,
                   broken=broken_limits(result, setup.spec, tip_bound=setup.spec.tip_bound))
        if controller == "robust-plan":
            band = setup.spec.robust_band
            assert band is not None
            out["band_settling"] = [
                mc.simulate_move(setup, mc.scale_first_mode(design, share * band), spec)
                .metrics.settling_time for share in (-1.0, -0.5, 0.5, 1.0)]
    return out


def limits_of(design_map: dict, robust: bool = True) -> dict:
    """The machine's limits of its own move (picklable); ``robust=False`` leaves out the robust
    open-loop minimum (its band's linear program is most of the time)."""
    from mdfms_ctrl.control.controllers import move_limits
    from mdfms_ctrl.model.parameters import design_from_mapping
    from mdfms_ctrl.threads import single_threaded_blas

    design = design_from_mapping(design_map)
    with single_threaded_blas():
        return move_limits(design, mc.MoveSpec.for_design(design), robust=robust).as_json()


def rigid_time(spec: mc.MoveSpec) -> float:
    """The unshaped trapezoid's duration, s."""
    from mdfms_ctrl.control.planner import rigid_minimum_time

    return rigid_minimum_time(spec.distance, spec.v_max, spec.a_max)
