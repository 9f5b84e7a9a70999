"""mdfms-ctrl: control design for motor-driven flexible manipulators.

The package's modules, in the order of its architecture (each depends only on those above it):

``errors``        the exception hierarchy
``checks``        argument checks: one message shape for every bad argument
``parameters``    design files: load, validate, override (``load_design``)
``beam``          the arm: exact modes, the seed's assumed modes, Rayleigh-Ritz matrices
``drive``         the motor's constants and torque laws, the screw and the load torque
``plant``         the coupled model as python-control systems (``build_model``, ``linear_model``)
``compiled_step`` the simulator's inner loop compiled with numba (for long runs)
``simulate``      a fast fixed-step simulator of the nonlinear plant
``closed_form``   the seed's closed-form responses, as references for the one-way model
``analysis``      frequency responses of every path, resonances, the modal table
``metrics``       move metrics with exact definitions
``closed_loop``   the controller protocol, sensors, drive limits and the closed-loop simulation
``records``       records of a rig's measurements: the CSV format, read, written, checked
``moves``         rest-to-rest reference moves and their supply-frequency commands
``shaping``       input shapers (ZV ... three-hump EI), multi-mode and sample-aligned
``lqg``           LQR/LQG with integral action and a Kalman filter
``interior_point`` QPs (and cones) to high accuracy with Clarabel, duals in OSQP's convention
``mpc``           model-predictive control on OSQP (condensed QP, safe fallback)
``mpc_reference`` the same QP in the textbook sparse OSQP layout and in cvxpy (tests, benchmarks)
``planner``       one long-horizon QP for a whole move; minimum-time search
``adaptive``      the adaptive MPC: a bank of plans and MPCs, a supervisor that identifies the arm
``replanning``    the MPC that estimates the arm from the strain during the move and re-plans
``paper``         the seed's study reproduced and its claims checked
``controllers``   named controllers on a design, simulated moves, settling bands
``excitation``    excitation tests a rig can safely run, for identification
``identification`` grey-box identification of the arm from records: a calibrated design
``codegen``       the MPC as C: OSQP's generated embedded solver and the loop around it
``export``        command tables, the LQG and the MPC as C, for a drive, a PLC or a microcontroller
``console``       terminal output: engineering notation, progress bars
``plotting``      figures of results and shapers
``sweep``         robustness sweeps on local processes or a Dask cluster
``report``        the one-command HTML report
``bench``         speed benchmarks
``cli``           the ``mdfms-ctrl`` command
"""

from __future__ import annotations

import logging

from . import plotting
from .beam import clamped_free_roots, exact_frequencies_hz, rayleigh_ritz, tip_mass_roots
from .closed_loop import ClosedLoopResult, Controller, Measurement, Sensors, run_closed_loop
from .controllers import (
    CONTROLLERS,
    MoveSpec,
    default_sample_time,
    make_controller,
    scale_first_mode,
    settling_band,
    simulate_move,
)
from .drive import drive_constants, electromagnetic_torque
from .errors import MdfmsError, ParameterError, SolverError
from .lqg import LQGController, LQGDesign, LQGWeights, bryson_weights, design_lqg
from .moves import FeedforwardController, Move, frequency_command, s_curve_move, trapezoidal_move
from .parameters import Design, apply_overrides, design_to_mapping, load_design, seed_design
from .plant import (
    CoupledModel,
    build_model,
    coupled_modes,
    linear_model,
    nonlinear_system,
    operating_point,
)
from .plotting import plot_overlay, plot_result, plot_sensitivity
from .shaping import Shaper, design_shaper, residual_vibration, shape_move, single_mode_shaper
from .simulate import FixedStepIntegrator, simulate

__all__ = [
    "CONTROLLERS",
    "ClosedLoopResult",
    "Controller",
    "CoupledModel",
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
    "coupled_modes",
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
