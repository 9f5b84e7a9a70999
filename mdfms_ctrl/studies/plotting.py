"""Figures of closed-loop results and shapers (matplotlib ``Figure`` objects; nothing is shown).

Computing and drawing are apart, as in python-control: the functions here take results and return
a :class:`matplotlib.figure.Figure`, which the caller saves (``fig.savefig(path)``). They use the
object-oriented API, so no global pyplot state is touched.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from ..control.cycles import CycleResult
from ..control.shaping import Shaper, residual_vibration
from ..model.analysis import PATHS, frequency_values, path_system
from ..model.closed_loop import ClosedLoopResult
from ..model.parameters import Design
from ..model.plant import build_model
from ..rig.result import IdentificationResult

__all__ = ["FAMILIES", "bode_modes_figure", "bode_paths_figure", "identification_figures",
           "plot_cycle", "plot_families", "plot_overlay", "plot_result", "plot_robustness",
           "plot_sensitivity", "pole_zero_figure", "save_bode_figures"]


def plot_result(result: ClosedLoopResult, *, title: str | None = None) -> Figure:
    """Slider position, tip deflection, supply frequency and motor torque of one run."""
    s = result.series
    fig = Figure(figsize=(8, 8), layout="constrained")
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(s["t"], 1e3 * s["slider_pos"], label="slider")
    axes[0].axhline(1e3 * result.target, color="0.6", linestyle="--", label="target")
    axes[0].set_ylabel("slider position [mm]")
    axes[1].plot(s["t"], 1e3 * s["tip_deflection"], color="C1")
    axes[1].set_ylabel("tip deflection [mm]")
    axes[2].plot(s["t"], s["supply_freq"], label="applied")
    axes[2].step(s["t"], s["command"], where="post", linestyle=":", label="command")
    axes[2].set_ylabel("supply frequency [Hz]")
    axes[3].plot(s["t"], s["motor_torque"], color="C2")
    axes[3].set_ylabel("motor torque [N m]")
    axes[3].set_xlabel("time [s]")
    m = result.metrics
    for ax in axes:
        ax.grid(True, alpha=0.3)
        if m.settling_time is not None:
            ax.axvline(m.settling_time, color="k", alpha=0.3, linewidth=0.8)
    axes[0].legend(loc="lower right")
    axes[2].legend(loc="upper right")
    fig.suptitle(title or f"{result.name}: settling "
                 + ("never" if m.settling_time is None else f"{m.settling_time:.3f} s"))
    return fig


def plot_cycle(result: CycleResult) -> Figure:
    """A whole cycle: the slider with its stops, the tip deflection with the window, the supply
    frequency; each stop's time inside the window shaded."""
    s = result.series
    fig = Figure(figsize=(9, 7), layout="constrained")
    axes = fig.subplots(3, 1, sharex=True)
    axes[0].plot(s["t"], 1e3 * s["slider_pos"])
    axes[0].set_ylabel("slider position [mm]")
    axes[1].plot(s["t"], 1e3 * s["tip_deflection"], color="C1")
    window = 1e3 * result.cycle.window
    axes[1].axhspan(-window, window, color="0.85", label="window")
    axes[1].set_ylabel("tip deflection [mm]")
    axes[2].plot(s["t"], s["supply_freq"], color="C2")
    axes[2].set_ylabel("supply frequency [Hz]")
    axes[2].set_xlabel("time [s]")
    for seg in result.segments:
        axes[0].axhline(1e3 * seg.stop, color="0.6", linestyle="--", linewidth=0.8)
        if seg.inside_window is not None:
            for ax in axes:
                ax.axvspan(seg.inside_window, seg.handed_over, color="C2", alpha=0.12)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[1].legend(loc="upper right")
    time = result.cycle_time
    fig.suptitle(f"{result.controller}: cycle "
                 + ("never settled at every stop" if time is None else f"{time:.3f} s"))
    return fig


def plot_overlay(results: Sequence[ClosedLoopResult], *, title: str = "controllers") -> Figure:
    """Slider position and tip deflection of several runs, one colour each."""
    fig = Figure(figsize=(8, 6), layout="constrained")
    ax_pos, ax_tip = fig.subplots(2, 1, sharex=True)
    for i, result in enumerate(results):
        s = result.series
        ax_pos.plot(s["t"], 1e3 * s["slider_pos"], color=f"C{i}", label=result.name)
        ax_tip.plot(s["t"], 1e3 * s["tip_deflection"], color=f"C{i}", label=result.name)
    ax_pos.set_ylabel("slider position [mm]")
    ax_tip.set_ylabel("tip deflection [mm]")
    ax_tip.set_xlabel("time [s]")
    ax_tip.axhspan(-0.1, 0.1, color="0.9", zorder=0, label="0.1 mm")
    for ax in (ax_pos, ax_tip):
        ax.grid(True, alpha=0.3)
    ax_tip.legend(ncol=3, fontsize="small")
    fig.suptitle(title)
    return fig


def plot_sensitivity(shapers: Mapping[str, Shaper], freq_hz: float, damping: float, *,
                     ratios: np.ndarray | None = None) -> Figure:
    """Residual vibration (percent of the unshaped) against frequency ratio, for each shaper."""
    ratios = np.linspace(0.4, 1.8, 1401) if ratios is None else ratios
    fig = Figure(figsize=(7, 4.5), layout="constrained")
    ax = fig.subplots()
    for name, shaper in shapers.items():
        ax.plot(ratios, 100 * residual_vibration(shaper, ratios * freq_hz, damping), label=name)
    ax.axhline(5, color="0.5", linestyle="--", linewidth=0.8, label="5 %")
    ax.set_xlabel(f"actual / design frequency (design {freq_hz:.3g} Hz)")
    ax.set_ylabel("residual vibration [% of unshaped]")
    ax.set_ylim(0, 100)
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title("Shaper sensitivity, first mode")
    return fig


SIGNAL_UNITS = {"supply_freq": "Hz", "tip_deflection": "m", "slider_vel": "m/s",
                "slider_accel": "m/s^2", "load_torque": "N m", "root_strain": "strain"}
"""The SI unit of each signal of :data:`~mdfms_ctrl.model.analysis.PATHS` (the Bode axes' ratios)."""

FIGURE_DPI = 100


def _response(sys: Any, freq_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Magnitude in dB and unwrapped phase in degrees of a SISO python-control system
    (:func:`~mdfms_ctrl.model.analysis.frequency_values`)."""
    value = frequency_values(sys, 2 * np.pi * freq_hz)
    return 20 * np.log10(np.maximum(np.abs(value), 1e-300)), np.degrees(np.unwrap(np.angle(value)))


def _mark_modes(ax: Any, mode_hz: Sequence[float]) -> None:
    for f in mode_hz:
        ax.axvline(f, color="0.55", linestyle=":", linewidth=0.8, zorder=0)


def bode_paths_figure(design: Design, freq_hz: np.ndarray | None = None
                      ) -> tuple[Figure, dict[str, float]]:
    """Magnitude and phase of every path of :data:`~mdfms_ctrl.model.analysis.PATHS`, one-way (solid)
    against two-way coupling (dashed), the coupled plant's modes marked.

    Returns the figure and, per path ``"source->sink"``, the largest magnitude difference between
    the two couplings in dB over the plotted band (what the caption says about it).
    """
    from ..model.plant import coupled_modes

    freq_hz = np.logspace(-1, np.log10(300), 2000) if freq_hz is None else freq_hz
    one = build_model(design, coupling="one-way")
    two = build_model(design, coupling="two-way")
    modes = [f for f, _ in coupled_modes(two)]
    # margins set, not found by the constrained layout (1.5 of the figure's 2.5 s to save)
    fig = Figure(figsize=(11, 2.3 * len(PATHS) + 0.8))
    fig.subplots_adjust(left=0.08, right=0.99, bottom=0.05, top=0.97, hspace=0.35, wspace=0.18)
    axes = fig.subplots(len(PATHS), 2, sharex=True)
    differences = {}
    for row, (source, sink) in enumerate(PATHS):
        mag_ax, phase_ax = axes[row]
        curves = {}
        for model, label, style in ((one, "one-way", "-"), (two, "two-way", "--")):
            curves[label] = _response(path_system(model, source, sink), freq_hz)
            width = 1.6 if style == "-" else 1.1
            mag_ax.semilogx(freq_hz, curves[label][0], style, lw=width, label=label)
            phase_ax.semilogx(freq_hz, curves[label][1], style, lw=width, label=label)
        diff = float(np.max(np.abs(curves["one-way"][0] - curves["two-way"][0])))
        differences[f"{source}->{sink}"] = diff
        unit = f"{SIGNAL_UNITS[sink]}/{SIGNAL_UNITS[source]}"
        mag_ax.set_ylabel(f"|{sink} / {source}|\n[dB re 1 {unit}]", fontsize=9)
        phase_ax.set_ylabel("phase [deg]", fontsize=9)
        said = (f"two-way differs by up to {diff:.1f} dB" if diff >= 0.1
                else "one-way and two-way agree within 0.1 dB")
        mag_ax.set_title(f"{source} -> {sink}: {said}", fontsize=10, loc="left")
        for ax in (mag_ax, phase_ax):
            _mark_modes(ax, modes)
            ax.grid(True, which="both", alpha=0.25)
    axes[0, 0].legend(fontsize=9, loc="lower left")
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz] (dotted: the coupled plant's modes)")
        ax.set_xlim(freq_hz[0], freq_hz[-1])
    return fig, differences


def bode_modes_figure(design: Design, *, max_modes: int | None = None,
                      freq_hz: np.ndarray | None = None) -> Figure:
    """``supply_freq -> tip_deflection`` magnitude with 1 .. N assumed modes (two-way)."""
    freq_hz = np.logspace(-1, np.log10(300), 2000) if freq_hz is None else freq_hz
    n = design.model.modes if max_modes is None else max_modes
    fig = Figure(figsize=(9, 4.5), layout="constrained")
    ax = fig.subplots()
    for m in range(1, n + 1):
        mag, _ = _response(path_system(build_model(design, modes=m), "supply_freq",
                                       "tip_deflection"), freq_hz)
        ax.semilogx(freq_hz, mag, lw=2.2 - 1.4 * (m - 1) / max(1, n - 1),
                    label=f"{m} mode{'s' if m > 1 else ''}")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("|tip_deflection / supply_freq| [dB re 1 m/Hz]")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(ncol=3, fontsize=9)
    return fig


def pole_zero_figure(design: Design) -> Figure:
    """Poles and zeros of ``supply_freq -> tip_deflection`` (two-way) as natural frequency
    against damping ratio, both on log scales (a complex-plane map squashes the lightly damped
    arm poles onto the imaginary axis). Roots at the origin and zeros with negative damping
    (right half-plane) are counted in the title."""
    import control as ct

    sys = path_system(build_model(design, coupling="two-way"), "supply_freq", "tip_deflection")
    fig = Figure(figsize=(8, 4.8), layout="constrained")
    ax = fig.subplots()
    notes = []
    for roots, marker, label, color in ((ct.poles(sys), "x", "pole", "C0"),
                                        (ct.zeros(sys), "o", "zero", "C1")):
        roots = np.asarray(roots)
        wn = np.abs(roots)
        at_origin = wn < 1e-9
        if at_origin.any():
            count = int(at_origin.sum())
            notes.append(f"{count} {label}{'s' if count > 1 else ''} at the origin")
        roots, wn = roots[~at_origin], wn[~at_origin]
        damping = -roots.real / wn
        rhp = damping <= 0
        if rhp.any():
            count = int(rhp.sum())
            notes.append(f"{count} {label}{'s' if count > 1 else ''} in the right half-plane "
                         "(not drawn)")
        style = ({"c": color} if marker == "x" else {"facecolors": "none", "edgecolors": color})
        ax.scatter(wn[~rhp] / (2 * np.pi), damping[~rhp], marker=marker, s=50,
                   label=f"{label}s", **style)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("natural frequency [Hz]")
    ax.set_ylabel("damping ratio")
    ax.grid(True, which="both", alpha=0.25)
    ax.legend(loc="lower right")
    ax.set_title("supply_freq -> tip_deflection, two-way" + (f" ({'; '.join(notes)})"
                                                              if notes else ""), fontsize=10)
    return fig


def save_bode_figures(design: Design, out_dir: str | Path, *, max_modes: int | None = None
                      ) -> dict[str, Any]:
    """The frequency-response figures of a design, saved as PNGs into ``out_dir``.

    ``bode_paths.png`` (:func:`bode_paths_figure`), ``bode_modes.png``
    (:func:`bode_modes_figure`), ``pole_zero.png`` (:func:`pole_zero_figure`). Returns
    ``{"figures": [file names], "coupling_difference_db": {path: dB}}``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths, differences = bode_paths_figure(design)
    figures = {"bode_paths.png": paths,
               "bode_modes.png": bode_modes_figure(design, max_modes=max_modes),
               "pole_zero.png": pole_zero_figure(design)}
    for name, fig in figures.items():
        fig.savefig(out / name, dpi=FIGURE_DPI)
    return {"figures": list(figures), "coupling_difference_db": differences}


FAMILIES = (("open loop: unshaped and shapers", ("unshaped", "zv", "zvd", "zvdd", "ei", "ei2",
                                                  "ei3")),
            ("feedback", ("lqr", "lqg")),
            ("model-predictive", ("mpc-bank", "mpc-plan")))
"""The time-response panels: each controller in the family's panel."""


def plot_families(results: Sequence[ClosedLoopResult], *, tip_tolerance: float = 1e-4,
                  settling: Mapping[str, float | None] | None = None) -> Figure:
    """Small multiples of the time responses: one column per family of :data:`FAMILIES` on a
    common time axis; rows: slider position, tip deflection, and the tip deflection's magnitude
    on a log scale with the tolerance band shaded and each run's settling time marked (a dot on
    the band's edge)."""
    by_name = {r.name: r for r in results}
    families = [(title, [by_name[n] for n in names if n in by_name]) for title, names in FAMILIES]
    families = [f for f in families if f[1]]
    extra = [r for r in results if not any(r.name in names for _, names in FAMILIES)]
    if extra:
        families.append(("other", extra))
    end = max(float(r.series["t"][-1]) for r in results)
    fig = Figure(figsize=(4.2 * len(families), 8.4), layout="constrained")
    axes = fig.subplots(3, len(families), sharex=True, squeeze=False)
    styles = ("-", "--", "-.", ":")
    limit = 1e3 * tip_tolerance
    for col, (title, runs) in enumerate(families):
        pos_ax, tip_ax, log_ax = axes[:, col]
        log_ax.axhspan(1e-4, limit, color="C2", alpha=0.15, lw=0, label=f"< {limit:g} mm")
        tip_ax.axhspan(-limit, limit, color="C2", alpha=0.15, lw=0)
        for i, r in enumerate(runs):
            s = r.series
            style = {"color": f"C{i}", "linestyle": styles[i % len(styles)], "lw": 1.2}
            pos_ax.plot(s["t"], 1e3 * s["slider_pos"], label=r.name, **style)
            tip_ax.plot(s["t"], 1e3 * s["tip_deflection"], **style)
            log_ax.semilogy(s["t"], np.maximum(1e3 * np.abs(s["tip_deflection"]), 1e-4),
                            **{**style, "lw": 0.8})
            settle = (settling or {}).get(r.name, r.metrics.settling_time)
            if settle is not None:
                log_ax.plot([settle], [limit], "o", color=f"C{i}", ms=6, mec="k", mew=0.5)
        pos_ax.set_title(title, fontsize=10)
        pos_ax.legend(fontsize=8, loc="lower right")
        log_ax.set_ylim(1e-3, 30)
        log_ax.set_xlabel("time [s]")
        for ax in (pos_ax, tip_ax, log_ax):
            ax.grid(True, alpha=0.3)
            ax.set_xlim(0, end)
    axes[0, 0].set_ylabel("slider position [mm]")
    axes[1, 0].set_ylabel("tip deflection [mm]")
    axes[2, 0].set_ylabel("|tip deflection| [mm]\n(dot: settled)")
    axes[2, 0].legend(fontsize=8, loc="upper right")
    return fig


def plot_robustness(first_mode_error: Sequence[float], residual_m: Sequence[float | None], *,
                    controller: str, levels: Mapping[str, float]) -> Figure:
    """Residual vibration (mm) against first-mode frequency error (%), the nominal plant marked,
    horizontal lines at ``levels`` (label -> metres); points without a value drawn at the top."""
    error = 100 * np.asarray(first_mode_error, dtype=float)
    value = np.array([np.nan if v is None else 1e3 * v for v in residual_m], dtype=float)
    fig = Figure(figsize=(8, 4.5), layout="constrained")
    ax = fig.subplots()
    ax.plot(error, value, "o-", ms=4, lw=1, label=f"{controller}, residual vibration")
    nominal = int(np.argmin(np.abs(error)))
    ax.plot(error[nominal], value[nominal], "*", ms=14, color="C3",
            label=f"nominal plant ({error[nominal]:+.1f} %)")
    for i, (label, level) in enumerate(levels.items()):
        ax.axhline(1e3 * level, color=f"C{i + 4}", linestyle="--", lw=1, label=label)
    ax.set_yscale("log")
    ax.set_xlabel("first-mode frequency error [%]")
    ax.set_ylabel("residual tip vibration [mm]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=9)
    return fig


def identification_figures(result: IdentificationResult) -> dict[str, Figure]:
    """The identification's figures, by file stem: per record the measured and simulated channels
    (``fit_<i>``) and their residuals (``residuals_<i>``), and the empirical frequency response
    slider position -> root strain over the fitted model's (``frequency_response_<i>``)."""
    figures: dict[str, Figure] = {}
    for i, (source, prediction, response) in enumerate(zip(
            result.records, result.predictions, result.frequency_response, strict=True)):
        measured = result.measured[i]
        t = measured["t"]
        channels = [c for c in ("root_strain", "tip_accel") if c in prediction]
        units = {"root_strain": ("root strain [ue]", 1e6),
                 "tip_accel": ("tip accel., integrated [mm]", 1e3)}
        fig = Figure(figsize=(9, 2.8 * len(channels) + 0.6), layout="constrained")
        axes = np.atleast_1d(fig.subplots(len(channels), 1, sharex=True))
        for ax, name in zip(axes, channels, strict=True):
            label, scale = units[name]
            ax.plot(t, scale * measured[name], lw=0.8, label="measured (filtered)")
            ax.plot(t, scale * prediction[name], lw=0.8, ls="--", label="identified model")
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
        axes[0].legend(loc="upper right")
        axes[-1].set_xlabel("time [s]")
        fig.suptitle(f"{source}: measured and simulated")
        figures[f"fit_{i + 1}"] = fig
        fig = Figure(figsize=(9, 2.4 * len(channels) + 0.6), layout="constrained")
        axes = np.atleast_1d(fig.subplots(len(channels), 1, sharex=True))
        for ax, name in zip(axes, channels, strict=True):
            label, scale = units[name]
            ax.plot(t, scale * (prediction[name] - measured[name]), lw=0.7, color="C3")
            ax.set_ylabel("residual, " + label)
            ax.grid(True, alpha=0.3)
        axes[-1].set_xlabel("time [s]")
        fig.suptitle(f"{source}: residuals (model - measured)")
        figures[f"residuals_{i + 1}"] = fig
        if response:
            fig = Figure(figsize=(8, 6), layout="constrained")
            mag, phase = fig.subplots(2, 1, sharex=True)
            f = response["freq_hz"]
            good = response["coherence"] > 0.8
            mag.loglog(f, np.abs(response["measured"]), ".", ms=2, color="0.6",
                       label="empirical (all)")
            mag.loglog(f[good], np.abs(response["measured"][good]), ".", ms=3, color="C0",
                       label="empirical, coherence > 0.8")
            mag.loglog(f, np.abs(response["model"]), color="C1", label="identified model")
            mag.set_ylabel("|root strain / slider position| [1/m]")
            mag.legend(loc="lower right")
            mag.grid(True, which="both", alpha=0.3)
            phase.semilogx(f[good], np.degrees(np.angle(response["measured"][good])), ".", ms=3)
            phase.semilogx(f, np.degrees(np.angle(response["model"])), color="C1")
            phase.set_ylabel("phase [deg]")
            phase.set_xlabel("frequency [Hz]")
            phase.grid(True, which="both", alpha=0.3)
            for row in result.modes[:3]:
                for ax in (mag, phase):
                    ax.axvline(row["identified_freq_hz"], color="C1", lw=0.6, ls=":")
            fig.suptitle(f"{source}: slider position -> root strain, Welch estimate over the "
                         "fitted model")
            figures[f"frequency_response_{i + 1}"] = fig
    return figures
