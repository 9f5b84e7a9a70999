"""Every controller on every machine of designs/machines/, held to the family's targets, and
the same on machines drawn at random from the family's ranges (tests/machines.py).

Targets (each against that machine's own limits, mdfms_ctrl.control.limits, the same tip bound):
``mpc``, ``mpc-plan`` and ``mpc-bank`` settle within 3 % of the vibration-free limit; ZV and ZVD
within their shaper's duration of the unshaped move and a sample; the EI and multi-hump shapers
settle; LQG within 25 % of the vibration-free limit; ``robust-plan`` within 8 % of its robust
limit and settled on the arms of its band; no controller raises, none breaks the limits it was
given. Where a machine misses a target today, its entry in :data:`KNOWN` says by how much and
why, as a strict expected failure: it fails the suite the day it passes, to be taken out.
"""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from machines import limits_of, random_machine, run_controller

import mdfms_ctrl as mc
from mdfms_ctrl.model.parameters import design_to_mapping

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[1]
MACHINES = sorted(p.stem for p in (ROOT / "designs" / "machines").glob("*.toml"))
TARGETS = ("mpc-family", "zv-zvd", "shapers-settle", "lqg", "robust-plan", "clean-runs")

KNOWN = {
    ("undamped-seed-drive", "robust-plan"): "the undamped -30 % and -15 % arms never settle "
    "(0.118 and 0.115 mm left): the band's arms are sampled 0.63 % apart in first-mode error, "
    "close enough for the first mode, not for the higher ones (the -30 % arm, between two samples, "
    "keeps 60 um in its second mode); damped, those die out after the move, undamped they ring on. "
    "On the plan's own four-mode model the residual between samples reaches 131 um (at -15.7 %); "
    "adding arms where it passes the plan's tolerance and planning again converges (2.015 -> "
    "2.020 s) but takes about 590 arms and minutes of planning",
}


@functools.cache
def family_member(machine: str) -> dict:
    """Every controller's run and the limits of one machine, computed once per process (its
    tests are one xdist group: ``.ci/run``'s slow step spreads the machines over its workers).
    The default ``mpc`` is run once, as the controller it is on that machine
    (:func:`~mdfms_ctrl.control.controllers.controller_for`, from the same spec)."""
    design = mc.load_design(ROOT / "designs" / "machines" / f"{machine}.toml")
    twin = mc.controller_for("mpc", design)
    spec = mc.MoveSpec.for_design(design)
    assert spec.for_controller("mpc", design) == spec.for_controller(twin, design), machine
    mapping = design_to_mapping(design)
    runs = {c: run_controller(mapping, c) for c in mc.CONTROLLERS if c != "mpc"}
    runs["mpc"] = {**runs[twin], "controller": "mpc"}
    return {"limits": limits_of(mapping), "runs": runs}


def check(machine: dict, target: str) -> None:
    """Assert one target on one machine's runs (module docstring)."""
    limits, runs = machine["limits"], machine["runs"]
    free, robust = limits["vibration_free_minimum_s"], limits["robust_minimum_s"]
    if target == "clean-runs":
        assert not [r["error"] for r in runs.values() if "error" in r]
        assert {c: r["broken"] for c, r in runs.items() if r["broken"] and c != "unshaped"} == {}
        return
    for name in {"mpc-family": ("mpc", "mpc-plan", "mpc-bank"), "zv-zvd": ("zv", "zvd"),
                 "shapers-settle": ("zvdd", "ei", "ei2", "ei3"), "lqg": ("lqg",),
                 "robust-plan": ("robust-plan",)}[target]:
        run = runs[name]
        settling = run["settling"]
        assert settling is not None, name
        if target == "mpc-family":
            assert settling <= 1.03 * free, (name, settling, free)
        elif target == "zv-zvd":
            assert settling <= run["rigid"] + run["shaper"] + run["dt"] + 1e-9, (name, settling)
        elif target == "lqg":
            assert settling <= 1.25 * free, (name, settling, free)
        elif target == "robust-plan":
            assert settling <= 1.08 * robust, (settling, robust)
            assert all(t is not None and t <= 1.08 * robust for t in run["band_settling"]), run


@pytest.mark.parametrize("target", TARGETS)
@pytest.mark.parametrize("machine", [pytest.param(m, marks=pytest.mark.xdist_group(f"machine-{m}"))
                                     for m in MACHINES])
def test_every_controller_meets_its_target_on_every_machine(machine, target):
    runs = family_member(machine)
    if (machine, target) in KNOWN:
        with pytest.raises(AssertionError):  # a known miss: it must still miss
            check(runs, target)
        pytest.xfail(KNOWN[(machine, target)])
    check(runs, target)


@pytest.mark.xdist_group("machine-stiff-fast")
def test_the_stiff_fast_arms_plan_is_at_its_vibration_free_limit():
    """The stiff, fast arm's minimum-time plan (its family run's ``mpc-plan``) is within 0.5 % of
    the machine's vibration-free limit (the linear program of mdfms_ctrl.control.limits,
    independent of the planner): 1.156 s against 1.154 s. While the planner solved a plan that
    broke a left-out limit again with every row, each such solve failed with a numerical error
    and the search stopped at 1.188 s, 2.9 % over (tests/test_mpc.py, the 1.160 s plan)."""
    runs = family_member("stiff-fast")
    free, planned = runs["limits"]["vibration_free_minimum_s"], runs["runs"]["mpc-plan"]["planned"]
    assert free <= planned <= 1.005 * free, (planned, free)


RANDOM_MACHINES = 20
RANDOM_SEED = 2026
RANDOM_CONTROLLERS = ("zv", "zvd", "ei", "ei3", "lqg", "mpc-plan", "mpc")
"""The controllers tried on the random draws: the default ``mpc`` (the re-planner: every draw
states the seed's +/-30 % band) among them; the MPC bank on 20 machines is past the slow checks'
time (the family above holds it)."""


@functools.cache
def random_designs() -> tuple[dict, ...]:
    """The seeded draws, as mappings (each draw's generator state follows the ones before)."""
    rng = np.random.default_rng(RANDOM_SEED)
    return tuple(design_to_mapping(random_machine(rng)) for _ in range(RANDOM_MACHINES))


@functools.cache
def draw_limits(i: int) -> dict:
    """Draw ``i``'s limits (no robust-plan on the draws: no robust limit)."""
    return limits_of(random_designs()[i], False)


RANDOM_KNOWN = {
    # draw 4: a 0.34 m strip 1.3 mm thick under a 0.55 kg end effector (first mode 1.78 Hz, 198
    # tolerances of quasi-static deflection): the plan is 4.1 % over the limit; its two-mode
    # model's first mode is 0.15 % stiff (141 um left on the plant), the three-mode plan it takes
    # 30 ms longer (docs/notes, note 23)
    "mpc-plan": [4],
    # the same draw: the re-planner's first plan is the plan's (4.5 % over the limit)
    "mpc": [4],
}
"""The draws that miss a target today: the test holds the misses to exactly these, so that a
change that makes one meet its target, or another miss, fails it (and updates this table)."""


@pytest.mark.parametrize("draw", [pytest.param(i, marks=pytest.mark.xdist_group(f"draw-{i}"))
                                  for i in range(RANDOM_MACHINES)])
def test_random_machines_from_the_familys_ranges(draw):
    """On 20 seeded draws: no controller raises or breaks its limits; ZV and ZVD settle within
    their shaper and a sample; EI and EI3 settle; LQG and the plan within their targets: every
    draw but those :data:`RANDOM_KNOWN` lists (each draw a test, one xdist group)."""
    design, free = random_designs()[draw], draw_limits(draw)["vibration_free_minimum_s"]
    misses = set()
    for name in RANDOM_CONTROLLERS:
        run = run_controller(design, name)
        if "error" in run or run["broken"]:
            misses.add("clean")
        if not _meets(name, run, free):
            misses.add(name)
    assert misses == {name for name, known in RANDOM_KNOWN.items() if draw in known}, misses


@pytest.mark.xdist_group("draw-1")
def test_the_bank_tracks_the_strongly_excited_draw():
    """Draw 1, a 0.49 m move that swings a 1.29 m steel arm's tip 36 mm: the bank's filter
    expects the strain the nonlinear model makes under the drive's command (its slew within each
    sample, the torque curve, six modes), and its nominal member settles within 3 % of the limit.
    Expecting the linear zero-order-hold model's strain, 2.5 % of the peak off, it was
    18.3 % over: the filter took the difference for a deviation and steered the move off its plan
    (docs/controllers.md, "The reference's strain"). It is no gain on the design's own model only:
    on a machine whose torque curve breaks down 10 % lower, or whose drive slews 25 % faster, than
    the design says, the same controller settles as soon (1.535 s each; 1.757 and 1.736 s with
    the linear model's strain)."""
    from mdfms_ctrl.control.controllers import broken_limits
    from mdfms_ctrl.model.parameters import design_from_mapping

    design = design_from_mapping(random_designs()[1])
    spec = mc.MoveSpec.for_design(design)
    free = draw_limits(1)["vibration_free_minimum_s"]
    setup = mc.make_controller("mpc-bank", design, spec)
    assert setup.spec is not None
    plants = {"as designed": design,
              "breakdown 10 % lower": design.replace(
                  **{"motor.overload_factor": 0.9 * design.motor.overload_factor}),
              "slew 25 % faster": design.replace(
                  **{"drive.max_frequency_rate": 1.25 * design.drive.max_frequency_rate})}
    for label, plant in plants.items():
        result = mc.simulate_move(setup, plant, spec)
        assert not broken_limits(result, setup.spec, tip_bound=setup.spec.tip_bound), label
        settling = result.metrics.settling_time
        assert settling is not None and settling <= 1.03 * free, (label, settling, free)


def _meets(name: str, run: dict, free: float) -> bool:
    """Whether one run on a random draw meets its controller's target (module docstring)."""
    settling = run.get("settling")
    if settling is None:
        return False
    if name in ("zv", "zvd"):
        return settling <= run["rigid"] + run["shaper"] + run["dt"] + 1e-9
    return settling <= {"lqg": 1.25, "mpc-plan": 1.03, "mpc": 1.03}.get(name, np.inf) * free
