"""mdfms-ctrl: control design for motor-driven flexible manipulators.

The package's modules, in the order of its architecture (each depends only on those above it):

``errors``        the exception hierarchy
``parameters``    design files: load, validate, override (``load_design``)
``beam``          the arm: exact modes, the seed's assumed modes, Rayleigh-Ritz matrices
``drive``         the motor's constants and torque laws, the screw and the load torque
``plant``         the coupled model as python-control systems (``build_model``, ``linear_model``)
``simulate``      a fast fixed-step simulator of the nonlinear plant
``closed_form``   the seed's closed-form responses, as references for the one-way model
``cli``           the ``mdfms-ctrl`` command
"""

from __future__ import annotations

import logging

from .beam import clamped_free_roots, exact_frequencies_hz, rayleigh_ritz, tip_mass_roots
from .drive import drive_constants, electromagnetic_torque
from .errors import MdfmsError, ParameterError, SolverError
from .parameters import Design, apply_overrides, load_design, seed_design
from .plant import (
    CoupledModel,
    build_model,
    coupled_modes,
    linear_model,
    nonlinear_system,
    operating_point,
)
from .simulate import FixedStepIntegrator, simulate

__all__ = [
    "CoupledModel",
    "Design",
    "FixedStepIntegrator",
    "MdfmsError",
    "ParameterError",
    "SolverError",
    "apply_overrides",
    "build_model",
    "clamped_free_roots",
    "coupled_modes",
    "drive_constants",
    "electromagnetic_torque",
    "exact_frequencies_hz",
    "linear_model",
    "load_design",
    "nonlinear_system",
    "operating_point",
    "rayleigh_ritz",
    "seed_design",
    "simulate",
    "tip_mass_roots",
]

__version__ = "0.1.0"

logging.getLogger(__name__).addHandler(logging.NullHandler())
