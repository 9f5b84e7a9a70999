"""mdfms-ctrl: control design for motor-driven flexible manipulators.

The package is five layers, each a folder that depends only on the ones above it:

``model``    the plant: design files, the arm's modes, the drive, the coupled model, simulation
``control``  controllers: moves, shapers, LQG, MPC, planners, the adaptive bank, the re-planner
``rig``      the rig: records, excitation tests, grey-box identification
``deploy``   exports for the machine: command tables and controllers as C
``studies``  the seed's paper, figures, sweeps, the report, benchmarks

with ``errors``, ``checks`` and ``threads`` (the exceptions, argument checks and BLAS thread pools
every layer uses), ``console`` (terminal output) and ``cli`` (the ``mdfms-ctrl`` command) beside them.
"""

from __future__ import annotations

import logging

from .control.bands import settling_band
from .control.controllers import controller_for, make_controller, simulate_move
from .control.cycles import Cycle, CycleResult, cycle_limit, run_cycle
from .control.lqg import LQGController, LQGDesign, LQGWeights, bryson_weights, design_lqg
from .control.moves import FeedforwardController, Move, frequency_command, s_curve_move, trapezoidal_move
from .control.shaping import Shaper, design_shaper, residual_vibration, shape_move, single_mode_shaper
from .control.spec import CONTROLLERS, MoveSpec, default_sample_time, scale_first_mode
from .errors import MdfmsError, ParameterError, SolverError
from .model.beam import clamped_free_roots, exact_frequencies_hz, rayleigh_ritz, tip_mass_roots
from .model.closed_loop import ClosedLoopResult, Controller, Measurement, Sensors, run_closed_loop
from .model.drive import drive_constants, electromagnetic_torque
from .model.parameters import Design, apply_overrides, design_to_mapping, load_design, seed_design
from .model.plant import (
    CoupledModel,
    build_model,
    coupled_modes,
    linear_model,
    nonlinear_system,
    operating_point,
)
from .model.simulate import FixedStepIntegrator, simulate
from .studies import plotting
from .studies.plotting import plot_overlay, plot_result, plot_sensitivity

__all__ = [
    "CONTROLLERS",
    "ClosedLoopResult",
    "Controller",
    "CoupledModel",
    "Cycle",
    "CycleResult",
    "Design",
    "FeedforwardController",
    "FixedStepIntegrator",
    "LQGController",
    "LQGDesign",
    "LQGWeights",
    "MdfmsError",
    "Measurement",
    "Move",
    "MoveSpec",
    "ParameterError",
    "Sensors",
    "Shaper",
    "SolverError",
    "apply_overrides",
    "bryson_weights",
    "build_model",
    "clamped_free_roots",
    "controller_for",
    "coupled_modes",
    "cycle_limit",
    "default_sample_time",
    "design_lqg",
    "design_shaper",
    "design_to_mapping",
    "drive_constants",
    "electromagnetic_torque",
    "exact_frequencies_hz",
    "frequency_command",
    "linear_model",
    "load_design",
    "make_controller",
    "nonlinear_system",
    "operating_point",
    "plot_overlay",
    "plot_result",
    "plot_sensitivity",
    "plotting",
    "rayleigh_ritz",
    "residual_vibration",
    "run_closed_loop",
    "run_cycle",
    "s_curve_move",
    "scale_first_mode",
    "seed_design",
    "settling_band",
    "shape_move",
    "simulate",
    "simulate_move",
    "single_mode_shaper",
    "tip_mass_roots",
    "trapezoidal_move",
]

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())
