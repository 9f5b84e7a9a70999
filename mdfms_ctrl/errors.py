"""The toolbox's exceptions: a small flat hierarchy.

Every error the library raises on purpose derives from :class:`MdfmsError`, so a caller (the CLI
above all) can catch the toolbox's errors without catching programming mistakes. Each one also
subclasses the built-in exception a Python user would expect (``ValueError`` for bad parameters,
``RuntimeError`` for a solver that failed), as python-control does with ``ControlDimension``.
"""

from __future__ import annotations

__all__ = ["FallbackWarning", "MdfmsError", "ParameterError", "SolverError"]


class MdfmsError(Exception):
    """Base class of every error the toolbox raises on purpose."""


class ParameterError(MdfmsError, ValueError):
    """A parameter (design-file key, argument, option) is missing, mistyped or out of range.

    The message names the key, the value with its unit and the allowed range, on one line.
    """


class SolverError(MdfmsError, RuntimeError):
    """A numerical solver (root finder, integrator, QP) failed or produced a non-finite result."""


class FallbackWarning(RuntimeWarning):
    """A solver did not find what it was asked for and a safe command was used instead; the
    message says which (the CLI prints it as one of its warnings)."""
