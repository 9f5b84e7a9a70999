"""What an identification found (:func:`~mdfms_ctrl.rig.identification.identify`): the calibrated
design, the estimates with their intervals, what was held and why, and what the records told."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from numpy.typing import NDArray

from ..model.parameters import Design
from .information import RecordInformation

__all__ = ["IdentificationResult"]


@dataclass(frozen=True)
class IdentificationResult:
    """What :func:`identify` found.

    Attributes
    ----------
    design
        The calibrated design: the input design with the identified values.
    estimates
        ``{key: value}`` of every free parameter (SI; damping ratios as fractions).
    intervals
        ``{key: (low, high)}``, the 95 % intervals.
    standard_errors
        ``{key: (from the Jacobian, from the bootstrap)}``.
    correlation
        ``{"key1 / key2": correlation}`` of every pair of estimates.
    not_separable
        Sentences about pairs the records cannot separate (empty when all are separable).
    held
        Parameters asked for but held at the design's value, with the reason.
    fit
        Per record and channel: ``nrmse`` (RMS residual over the RMS of the measured signal about
        its mean) and ``vaf`` (variance accounted for, %).
    modes
        The coupled plant's modes of the calibrated design beside the design's: ``index``,
        ``design_freq_hz``, ``identified_freq_hz``, ``design_damping``, ``identified_damping``
        (and ``freq_interval_hz`` for the modes the fit determines).
    frequency_response
        Per record: ``freq_hz``, the empirical ``measured`` response slider position -> strain
        (Welch cross-spectra, complex), its ``coherence``, and the fitted model's ``model``.
    records
        The records' sources.
    information
        What each record can tell (:class:`~mdfms_ctrl.rig.information.RecordInformation`: the
        slider's travel, the strain's level, the gauge's noise, each mode's signal-to-noise).
    fisher_rank
        The rank of the Fisher information of the fitted parameters at the fit's start (as many
        as the parameters fitted: each is determined by the records).
    warnings
        What the user should know of this calibration, one sentence each (a fit's residual well
        over the gauge's noise, refits of the intervals that stopped at their limit).
    """

    design: Design
    estimates: dict[str, float]
    intervals: dict[str, tuple[float, float]]
    standard_errors: dict[str, tuple[float, float]]
    correlation: dict[str, float]
    not_separable: list[str]
    held: dict[str, str]
    fit: list[dict[str, Any]]
    modes: list[dict[str, Any]]
    frequency_response: list[dict[str, NDArray]] = field(repr=False)
    records: list[str] = field(default_factory=list)
    predictions: list[dict[str, NDArray]] = field(default_factory=list, repr=False)
    measured: list[dict[str, NDArray]] = field(default_factory=list, repr=False)
    """Per record, ``t`` and the measured channels as the fit compared them (filtered)."""
    information: list[RecordInformation] = field(default_factory=list)
    fisher_rank: int = 0
    warnings: list[str] = field(default_factory=list)

    def as_json(self) -> dict[str, Any]:
        """The result as plain JSON values (the ``identify --json`` payload)."""
        return {
            "records": self.records,
            "estimates": self.estimates,
            "intervals_95": {k: list(v) for k, v in self.intervals.items()},
            "standard_errors": {k: {"jacobian": v[0], "bootstrap": v[1]}
                                for k, v in self.standard_errors.items()},
            "correlation": self.correlation,
            "not_separable": self.not_separable,
            "held": self.held,
            "fit": self.fit,
            "modes": self.modes,
            "information": [info.as_json() for info in self.information],
            "fisher_rank": self.fisher_rank,
            "warnings": self.warnings,
        }
