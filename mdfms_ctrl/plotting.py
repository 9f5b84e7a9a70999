"""Figures of closed-loop results and shapers (matplotlib ``Figure`` objects; nothing is shown).

Computing and drawing are apart, as in python-control: the functions here take results and return
a :class:`matplotlib.figure.Figure`, which the caller saves (``fig.savefig(path)``). They use the
object-oriented API, so no global pyplot state is touched.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from .analysis import PATHS, path_system
from .closed_loop import ClosedLoopResult
from .identification import IdentificationResult
from .parameters import Design
from .plant import build_model
from .shaping import Shaper, residual_vibration

__all__ = ["identification_figures", "plot_overlay", "plot_result", "plot_sensitivity",
           "save_bode_figures"]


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


def save_bode_figures(design: Design, out_dir: str | Path, *, max_modes: int | None = None
                      ) -> list[str]:
    """Bode plots of every path (one-way against two-way), of 1..N modes, and a pole-zero map.

    Writes PNGs into ``out_dir`` and returns their file names. python-control's ``bode_plot`` and
    ``pole_zero_plot`` draw on pyplot; every figure is closed after it is saved.
    """
    import control as ct
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    n = design.model.modes if max_modes is None else max_modes
    two = build_model(design, coupling="two-way")
    one = build_model(design, coupling="one-way")
    omega = 2 * np.pi * np.logspace(-1, np.log10(300), 3000)
    names = []
    for source, sink in PATHS:
        systems = []
        for model, label in ((one, "one-way"), (two, "two-way")):
            sys = path_system(model, source, sink)
            sys.name = f"{label}"
            systems.append(sys)
        plt.figure(figsize=(8, 6))
        ct.bode_plot(systems, omega=omega, Hz=True, dB=True)
        plt.suptitle(f"{source} -> {sink} ({design.model.torque_law} law)")
        name = f"bode_{source}_to_{sink}.png"
        plt.savefig(out / name, dpi=100)
        plt.close("all")
        names.append(name)
    systems = []
    for m in range(1, n + 1):
        sys = path_system(build_model(design, modes=m), "supply_freq", "tip_deflection")
        sys.name = f"{m} mode{'s' if m > 1 else ''}"
        systems.append(sys)
    plt.figure(figsize=(8, 6))
    ct.bode_plot(systems, omega=omega, Hz=True, dB=True)
    plt.suptitle("supply_freq -> tip_deflection, 1 to N assumed modes")
    plt.savefig(out / "bode_modes.png", dpi=100)
    plt.close("all")
    names.append("bode_modes.png")
    plt.figure(figsize=(6, 6))
    ct.pole_zero_plot(path_system(two, "supply_freq", "tip_deflection"))
    plt.title("poles and zeros: supply_freq -> tip_deflection (two-way)")
    plt.savefig(out / "pole_zero.png", dpi=100)
    plt.close("all")
    names.append("pole_zero.png")
    return names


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
