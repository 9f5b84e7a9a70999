"""The seed's Section 3 study, reproduced in two configurations, and its claims checked.

Configurations (docs/model.md, section 8):

``seed``
    What the seed computes: one-way coupling, the ``seed`` torque law (Eq. 33 with Eq. 40), the seed's
    transmission (Eq. 19) and an undamped arm (Eq. 15).
``corrected``
    Two-way coupling, the Kloss law from standstill, 1 % modal damping.

Scenarios, each "ideal" (the slider's motion prescribed) and "coupled" (the motor starts from rest):

- velocity motion ``v``: ideal is Eq. 47 with an impulsive start (the arm undeformed and at rest in
  space when the slider jumps to ``v``; the seed gives no initial conditions); coupled is the motor
  started on the supply frequency whose steady motion is ``v`` (Eq. 45 with the slip of Eq. 48, or the
  torque law's own slip);
- acceleration motion ``a``: ideal is Eq. 50 from rest; coupled is a supply-frequency ramp
  ``f = p (a t / r + omega_sl) / (2 pi)`` with the slip speed ``omega_sl`` of the torque the
  acceleration needs (the seed's Eq. 51 is the slip-fraction version of the same compensation);
- supply frequency 40, 50, 60 Hz: the motor started on it (Figs. 6-7);
- Young's modulus and end-effector mass: the velocity motion at 0.05 m/s (Figs. 8-9).

The tip response's spectrum is the FFT of the Hann-windowed, zero-padded signal (Fig. 3).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..control.moves import slip_speed_for_torque
from ..model.closed_form import (
    modal_response_constant_accel,
    modal_response_velocity_start,
    tip_deflection,
)
from ..model.parameters import Design
from ..model.plant import CoupledModel, build_model, operating_point
from ..model.simulate import simulate

__all__ = [
    "CONFIGURATIONS", "Series", "check_claims", "configure", "run_study", "spectrum", "write_paper",
]

CONFIGURATIONS = ("seed", "corrected")
DT = 1e-3
VELOCITIES = (0.05, 0.1, 0.15)
ACCELERATIONS = (1.0, 1.5, 2.0)
FREQUENCIES = (40.0, 50.0, 60.0)
MODULI = (65e9, 113e9, 197e9)
TIP_MASSES = (0.010, 0.020, 0.050)


@dataclass(frozen=True)
class Series:
    """A time series of one scenario: tip deflection, slider velocity and acceleration."""

    t: NDArray[np.float64]
    tip: NDArray[np.float64]
    slider_vel: NDArray[np.float64] | None = None
    slider_accel: NDArray[np.float64] | None = None


def configure(design: Design, name: str) -> Design:
    """The design in one of :data:`CONFIGURATIONS`."""
    if name == "seed":
        return design.replace(**{"model.coupling": "one-way", "model.torque_law": "seed",
                                 "model.damping_ratio": 0.0})
    return design.replace(**{"model.coupling": "two-way", "model.torque_law": "kloss"})


def _arm_only(design: Design) -> CoupledModel:
    """The arm on a prescribed slider: the one-way model (its motor is not used)."""
    return build_model(design, coupling="one-way", torque_law="vf")


def ideal_velocity(design: Design, v: float, t: NDArray) -> Series:
    """Eq. 47 with an impulsive start."""
    model = _arm_only(design)
    return Series(t, tip_deflection(model, modal_response_velocity_start(model, t, v)),
                  np.full_like(t, v), np.zeros_like(t))


def ideal_acceleration(design: Design, a: float, t: NDArray) -> Series:
    """Eq. 50 from rest."""
    model = _arm_only(design)
    return Series(t, tip_deflection(model, modal_response_constant_accel(model, t, a)),
                  a * t, np.full_like(t, a))


def frequency_for_velocity(model: CoupledModel, v: float) -> float:
    """Supply frequency (Hz) whose steady motion is ``v`` (Eq. 45), found by fixed-point iteration."""
    p = model.drive.pole_pairs
    f = p * v / (2 * math.pi * model.ratio)
    for _ in range(20):
        op = operating_point(model, f)
        f *= v / op.slider_vel
    return f


def _coupled(model: CoupledModel, t: NDArray, f: float | Callable[[float], float]) -> Series:
    resp = simulate(model, t, f)
    labels = resp.output_labels
    vel = resp.outputs[labels.index("slider_vel")]
    return Series(t, resp.outputs[labels.index("tip_deflection")], vel, np.gradient(vel, t))


def coupled_velocity(design: Design, v: float, t: NDArray) -> Series:
    """The motor started from rest on the supply frequency of ``v``."""
    model = build_model(design)
    return _coupled(model, t, frequency_for_velocity(model, v))


def coupled_acceleration(design: Design, a: float, t: NDArray) -> Series:
    """A supply-frequency ramp with slip compensation for a constant acceleration ``a``."""
    model = build_model(design)
    c = model.drive
    compensation = model if model.torque_law == "kloss" else build_model(design, torque_law="vf")
    slip = float(slip_speed_for_torque(compensation,
                                       np.array(c.shaft_inertia * a / model.ratio + c.load_torque)))
    p = c.pole_pairs
    return _coupled(model, t, lambda tt: p * (a * (tt + DT / 2) / model.ratio + slip)
                    / (2 * math.pi))


def coupled_frequency(design: Design, f: float, t: NDArray) -> Series:
    """The motor started from rest on ``f`` Hz."""
    return _coupled(build_model(design), t, f)


def spectrum(t: NDArray, x: NDArray, *, pad: int = 8) -> tuple[NDArray, NDArray, float]:
    """One-sided amplitude spectrum of a Hann-windowed signal: (freq Hz, amplitude, bin width Hz)."""
    dt = float(t[1] - t[0])
    window = np.hanning(len(x))
    n = pad * len(x)
    amplitude = np.abs(np.fft.rfft((x - x.mean()) * window, n)) * 2 / window.sum()
    return np.fft.rfftfreq(n, dt), amplitude, 1.0 / (len(x) * dt)


def _peak_freq(t: NDArray, x: NDArray) -> tuple[float, float]:
    f, amp, width = spectrum(t, x)
    band = f > 0.5
    return float(f[band][np.argmax(amp[band])]), width


def run_study(design: Design) -> dict[str, Any]:
    """Every scenario in both configurations: series for the figures and numbers for the claims."""
    t_vel = np.arange(0, 2.0 + 1e-9, DT)
    t_acc = np.arange(0, 0.8 + 1e-9, DT)
    t_freq = np.arange(0, 0.4 + 1e-9, DT)
    study: dict[str, Any] = {}
    for config in CONFIGURATIONS:
        d = configure(design, config)
        rows: dict[str, Any] = {"velocity": {}, "acceleration": {}, "frequency": {},
                                "modulus": {}, "tip_mass": {}}
        for v in VELOCITIES:
            rows["velocity"][v] = (ideal_velocity(d, v, t_vel), coupled_velocity(d, v, t_vel))
        for a in ACCELERATIONS:
            rows["acceleration"][a] = (ideal_acceleration(d, a, t_acc),
                                       coupled_acceleration(d, a, t_acc))
        for f in FREQUENCIES:
            rows["frequency"][f] = coupled_frequency(d, f, t_freq)
        for e in MODULI:
            de = d.replace(**{"arm.youngs_modulus": e})
            rows["modulus"][e] = (ideal_velocity(de, 0.05, t_vel),
                                  coupled_velocity(de, 0.05, t_vel))
        for m in TIP_MASSES:
            dm = d.replace(**{"arm.tip_mass": m})
            rows["tip_mass"][m] = (ideal_velocity(dm, 0.05, t_vel),
                                   coupled_velocity(dm, 0.05, t_vel))
        study[config] = rows
    return study


def _peak(s: Series, t_max: float | None = None) -> float:
    mask = np.ones_like(s.t, bool) if t_max is None else s.t <= t_max
    return float(np.max(np.abs(s.tip[mask])))


def _rise_time(s: Series) -> float:
    final = s.slider_vel[-1]
    return float(s.t[np.argmax(s.slider_vel >= 0.9 * final)])


def check_claims(study: dict[str, Any]) -> list[dict[str, Any]]:
    """One row per claim of the seed's Sections 3-4, with the numbers of each configuration."""
    rows = []

    def add(claim: str, figure: str, numbers: dict[str, Any], verdicts: dict[str, bool],
            assumption: str) -> None:
        per = {c: ("holds" if verdicts[c] else "does not hold") for c in verdicts}
        overall = per["seed"] if per["seed"] == per["corrected"] else "depends"
        rows.append({"claim": claim, "figure": figure, "verdict": overall, "per_configuration": per,
                     "numbers": numbers, "assumption": assumption})

    impulsive = ("ideal velocity motion starts impulsively (the seed gives no initial conditions); "
                 "from rest relative to the slider Eq. 47 gives no vibration at all")
    nums, ok = {}, {}
    for c, r in study.items():
        ideal, coupled = r["velocity"][0.05]
        nums[c] = {"ideal_peak_mm": 1e3 * _peak(ideal), "coupled_peak_mm": 1e3 * _peak(coupled)}
        ok[c] = _peak(coupled) > _peak(ideal)
    add("Motor dynamics raise the vibration amplitude over the ideal case (velocity motion)",
        "fig2a", nums, ok, impulsive)
    nums, ok = {}, {}
    for c, r in study.items():
        ideal, coupled = r["acceleration"][1.0]
        early_ratio = _peak(coupled, 0.3) / _peak(ideal, 0.3)
        late = ideal.t > 0.3
        late_ratio = float(np.max(np.abs(coupled.tip[late])) / np.max(np.abs(ideal.tip[late])))
        nums[c] = {"ideal_peak_mm": 1e3 * _peak(ideal), "coupled_peak_mm": 1e3 * _peak(coupled),
                   "ratio_first_0.3s": early_ratio, "ratio_after_0.3s": late_ratio}
        ok[c] = _peak(coupled) > _peak(ideal) and early_ratio > late_ratio
    add("Motor dynamics raise the amplitude under acceleration motion, most at the start",
        "fig2b", nums, ok, "ideal acceleration starts from rest; coupled is a slip-compensated ramp")
    nums, ok = {}, {}
    for c, r in study.items():
        ideal, coupled = r["velocity"][0.05]
        fi, width = _peak_freq(ideal.t, ideal.tip)
        fc, _ = _peak_freq(coupled.t, coupled.tip)
        nums[c] = {"ideal_hz": fi, "coupled_hz": fc, "fft_bin_hz": width}
        ok[c] = abs(fi - fc) <= width
    add("The frequency content is alike, ideal and coupled", "fig3", nums, ok,
        "Hann window over 2 s; peaks compared within one FFT bin")
    for key, values, label, fig in (("velocity", VELOCITIES, "velocities", "fig4"),
                                    ("acceleration", ACCELERATIONS, "accelerations", "fig5")):
        nums, ok = {}, {}
        for c, r in study.items():
            peaks = [_peak(r[key][x][1]) for x in values]
            ratios = [_peak(r[key][x][1]) / _peak(r[key][x][0]) for x in values]
            nums[c] = {"coupled_peak_mm": [1e3 * p for p in peaks], "coupled_over_ideal": ratios}
            ok[c] = bool(np.all(np.diff(peaks) < 0) and np.all(np.diff(ratios) < 0))
        add(f"Higher {label} lower the amplitude and the motor's influence", fig, nums, ok,
            impulsive if key == "velocity" else "as fig2b")
    nums, ok_fast, ok_more = {}, {}, {}
    for c, r in study.items():
        rise = [_rise_time(r["frequency"][f]) for f in FREQUENCIES]
        peaks = [_peak(r["frequency"][f]) for f in FREQUENCIES]
        nums[c] = {"supply_hz": list(FREQUENCIES), "rise_time_90_s": rise,
                   "peak_tip_mm": [1e3 * p for p in peaks]}
        ok_fast[c] = bool(np.all(np.diff(rise) > 0))
        ok_more[c] = bool(np.all(np.diff(peaks) < 0))
    add("Lower supply frequencies respond faster", "fig6", nums, ok_fast,
        "rise time: to 90 % of the final slider speed, motor started from rest")
    add("Lower supply frequencies excite more vibration", "fig7", nums, ok_more,
        "peak tip deflection over 0.4 s after the start")
    for key, values, label, fig in (("modulus", MODULI, "A lower Young's modulus", "fig8"),
                                    ("tip_mass", TIP_MASSES, "A heavier end effector", "fig9")):
        nums, ok = {}, {}
        for c, r in study.items():
            amp = [_peak(r[key][x][1]) for x in values]
            freq = [_peak_freq(r[key][x][1].t, r[key][x][1].tip)[0] for x in values]
            nums[c] = {"values": list(values), "coupled_peak_mm": [1e3 * x for x in amp],
                       "frequency_hz": freq}
            if key == "modulus":  # amplitude falls and frequency rises with E
                ok[c] = bool(np.all(np.diff(amp) < 0) and np.all(np.diff(freq) > 0))
            else:  # amplitude rises and frequency falls with the tip mass
                ok[c] = bool(np.all(np.diff(amp) > 0) and np.all(np.diff(freq) < 0))
        add(f"{label} raises the amplitude and lowers the frequency", fig, nums, ok,
            "velocity motion 0.05 m/s, coupled start")
    return rows


# ------------------------------------------------------------------------------------------------
# Figures, CSVs and the claims table.
# ------------------------------------------------------------------------------------------------

_STYLE = {"seed": "-", "corrected": "--"}


def _figure(rows: int = 1, cols: int = 1, size: tuple[float, float] = (8, 4.5)) -> tuple[Any, Any]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=size, layout="constrained")
    return fig, fig.subplots(rows, cols, squeeze=False)


def _save(fig: Any, csv: dict[str, NDArray], out: Any, name: str) -> list[str]:
    fig.savefig(out / f"{name}.png", dpi=100)
    keys = list(csv)
    length = max(len(v) for v in csv.values())
    data = np.full((length, len(keys)), np.nan)
    for i, k in enumerate(keys):
        data[: len(csv[k]), i] = csv[k]
    np.savetxt(out / f"{name}.csv", data, delimiter=",", header=",".join(keys), comments="")
    return [f"{name}.png", f"{name}.csv"]


def write_paper(design: Design, out_dir: Any) -> dict[str, Any]:
    """Run the study and write fig2..fig9 (PNG and CSV), ``claims.json`` and ``claims.md``."""
    import json
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    study = run_study(design)
    files: list[str] = []
    # fig2: velocity (a) and acceleration (b), ideal against coupled
    fig, ax = _figure(1, 2, (11, 4.5))
    csv: dict[str, NDArray] = {}
    for j, (key, value, unit) in enumerate((("velocity", 0.05, "m/s"),
                                            ("acceleration", 1.0, "m/s^2"))):
        for c in CONFIGURATIONS:
            ideal, coupled = study[c][key][value]
            ax[0, j].plot(ideal.t, 1e3 * ideal.tip, "0.5", linestyle=_STYLE[c], linewidth=1,
                          label=f"ideal ({c})")
            ax[0, j].plot(coupled.t, 1e3 * coupled.tip, linestyle=_STYLE[c], label=f"coupled ({c})")
            csv[f"{key}_t_s"] = ideal.t
            csv[f"{key}_{c}_ideal_tip_m"] = ideal.tip
            csv[f"{key}_{c}_coupled_tip_m"] = coupled.tip
        ax[0, j].set(title=f"({'ab'[j]}) {key} {value} {unit}", xlabel="time [s]",
                     ylabel="tip deflection [mm]")
        ax[0, j].legend(fontsize="small")
    files += _save(fig, csv, out, "fig2")
    # fig3: spectra
    fig, ax = _figure()
    csv = {}
    for c in CONFIGURATIONS:
        for kind, s in zip(("ideal", "coupled"), study[c]["velocity"][0.05], strict=True):
            f, amp, _ = spectrum(s.t, s.tip)
            keep = f < 30
            ax[0, 0].plot(f[keep], 1e3 * amp[keep], linestyle=_STYLE[c], label=f"{kind} ({c})")
            peak = f[keep][np.argmax(amp[keep] * (f[keep] > 0.5))]
            ax[0, 0].annotate(f"{peak:.3f} Hz", (peak, 1e3 * amp[keep].max()), fontsize="small")
            csv["freq_hz"] = f[keep]
            csv[f"{c}_{kind}_amplitude_m"] = amp[keep]
    ax[0, 0].set(title="Tip response spectrum, velocity 0.05 m/s (Hann window)",
                 xlabel="frequency [Hz]", ylabel="amplitude [mm]")
    ax[0, 0].legend(fontsize="small")
    files += _save(fig, csv, out, "fig3")
    # fig4 and fig5: families, steady part
    for name, key, values in (("fig4", "velocity", VELOCITIES),
                              ("fig5", "acceleration", ACCELERATIONS)):
        fig, ax = _figure(1, 2, (11, 4.5))
        csv = {}
        for j, c in enumerate(CONFIGURATIONS):
            for i, x in enumerate(values):
                ideal, coupled = study[c][key][x]
                ax[0, j].plot(coupled.t, 1e3 * coupled.tip, color=f"C{i}", label=f"coupled {x:g}")
                ax[0, j].plot(ideal.t, 1e3 * ideal.tip, color=f"C{i}", linestyle=":",
                              label=f"ideal {x:g}")
                csv["t_s"] = ideal.t
                csv[f"{c}_{x:g}_ideal_tip_m"] = ideal.tip
                csv[f"{c}_{x:g}_coupled_tip_m"] = coupled.tip
            ax[0, j].set(title=f"{key} ({c})", xlabel="time [s]", ylabel="tip deflection [mm]")
            ax[0, j].legend(fontsize="x-small", ncol=2)
        files += _save(fig, csv, out, name)
    # fig6: slider velocity and acceleration; fig7: tip, under 40/50/60 Hz
    fig6, ax6 = _figure(2, 2, (11, 7))
    fig7, ax7 = _figure(1, 2, (11, 4.5))
    csv6: dict[str, NDArray] = {}
    csv7: dict[str, NDArray] = {}
    for j, c in enumerate(CONFIGURATIONS):
        for f in FREQUENCIES:
            s = study[c]["frequency"][f]
            ax6[0, j].plot(s.t, s.slider_vel, label=f"{f:g} Hz")
            ax6[1, j].plot(s.t, s.slider_accel, label=f"{f:g} Hz")
            ax7[0, j].plot(s.t, 1e3 * s.tip, label=f"{f:g} Hz")
            csv6["t_s"] = csv7["t_s"] = s.t
            csv6[f"{c}_{f:g}hz_slider_vel_m_s"] = s.slider_vel
            csv6[f"{c}_{f:g}hz_slider_accel_m_s2"] = s.slider_accel
            csv7[f"{c}_{f:g}hz_tip_m"] = s.tip
        ax6[0, j].set(title=f"slider velocity ({c})", ylabel="velocity [m/s]")
        ax6[1, j].set(title=f"slider acceleration ({c})", xlabel="time [s]",
                      ylabel="acceleration [m/s^2]")
        ax7[0, j].set(title=f"tip response ({c})", xlabel="time [s]", ylabel="tip deflection [mm]")
        for a in (ax6[0, j], ax6[1, j], ax7[0, j]):
            a.legend(fontsize="small")
    files += _save(fig6, csv6, out, "fig6")
    files += _save(fig7, csv7, out, "fig7")
    # fig8 and fig9: amplitude and frequency against E and tip mass
    for name, key, values, scale, label in (("fig8", "modulus", MODULI, 1e-9, "E [GPa]"),
                                            ("fig9", "tip_mass", TIP_MASSES, 1e3,
                                             "end-effector mass [g]")):
        fig, ax = _figure(1, 2, (11, 4.5))
        csv = {"value": np.array(values) * scale}
        for c in CONFIGURATIONS:
            for kind, idx in (("ideal", 0), ("coupled", 1)):
                amp = np.array([_peak(study[c][key][x][idx]) for x in values])
                freq = np.array([_peak_freq(study[c][key][x][idx].t, study[c][key][x][idx].tip)[0]
                                 for x in values])
                ax[0, 0].plot(csv["value"], 1e3 * amp, marker="o", linestyle=_STYLE[c],
                              label=f"{kind} ({c})")
                ax[0, 1].plot(csv["value"], freq, marker="o", linestyle=_STYLE[c],
                              label=f"{kind} ({c})")
                csv[f"{c}_{kind}_amplitude_m"] = amp
                csv[f"{c}_{kind}_frequency_hz"] = freq
        ax[0, 0].set(title="(a) response amplitude", xlabel=label, ylabel="peak tip [mm]")
        ax[0, 1].set(title="(b) response frequency", xlabel=label, ylabel="frequency [Hz]")
        ax[0, 0].legend(fontsize="small")
        files += _save(fig, csv, out, name)
    claims = check_claims(study)
    (out / "claims.json").write_text(json.dumps(claims, indent=2, default=float))
    lines = ["| claim | figure | verdict | seed | corrected | assumption |",
             "|---|---|---|---|---|---|"]
    for row in claims:
        per = row["per_configuration"]
        lines.append(f"| {row['claim']} | {row['figure']} | {row['verdict']} | {per['seed']} | "
                     f"{per['corrected']} | {row['assumption']} |")
    lines.append("")
    for row in claims:
        lines.append(f"- **{row['claim']}**: " + json.dumps(row["numbers"], default=float))
    (out / "claims.md").write_text("\n".join(lines) + "\n")
    files += ["claims.json", "claims.md"]
    return {"files": files, "claims": claims}
