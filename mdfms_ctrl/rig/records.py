"""Records of a rig's (or a simulated run's) measurements: the CSV format, read, written, checked.

A record (docs/identification.md) is a CSV file: optional comment lines starting with ``#``, a header
line, then one row per sample, uniformly sampled at 200 Hz to 10 kHz, the rig at rest at the start.
Columns (extra ones are ignored):

``t_s``             time, s
``supply_freq_hz``  the frequency command sent to the drive, Hz (signed: negative runs backwards)
``slider_pos_m``    slider position from the motor encoder, m, relative to the start (quantised)
``root_strain``     surface bending strain at the arm's clamped root (the gauge's gain and sign are
                    known to about 10 %: identification fits them)
``tip_accel_m_s2``  optional: the end effector's absolute acceleration along the slider axis, m/s^2

At least one of ``root_strain`` and ``tip_accel_m_s2`` must be present. :func:`read_record` refuses a
file without the required columns, with non-numeric, NaN or infinite values, with time that is not
increasing or not uniform, sampled outside 200 Hz-10 kHz, or shorter than 0.1 s, with one line naming
the problem; the identification also refuses a record shorter than one first-mode period.
:func:`record_from_result` makes a record of any simulated run (the recorder channels of
:class:`~mdfms_ctrl.model.closed_loop.ClosedLoopResult`).
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..checks import read_user_text
from ..errors import ParameterError
from ..model.closed_loop import ClosedLoopResult

__all__ = ["RATE_RANGE_HZ", "Record", "read_record", "record_from_result", "write_record"]

RATE_RANGE_HZ = (200.0, 10_000.0)
"""The sampling rates a record may have, Hz."""

MAX_RECORD_SAMPLES = 2_000_000
"""The most rows a record may hold (an hour at 500 Hz, 200 s at 10 kHz)."""

MAX_RECORD_BYTES = 400_000_000
"""The largest record file, bytes: the most rows at 200 characters each (``/dev/zero`` is not
read to the end of memory)."""

COLUMNS = {"t": "t_s", "supply_freq": "supply_freq_hz", "slider_pos": "slider_pos_m",
           "root_strain": "root_strain", "tip_accel": "tip_accel_m_s2"}


@dataclass(frozen=True)
class Record:
    """One record: uniformly sampled channels (SI), ``None`` for a channel that is absent.

    Attributes
    ----------
    t
        Sample times, s (uniform, increasing).
    supply_freq
        The frequency command sent to the drive, Hz.
    slider_pos
        Encoder slider position relative to the start, m.
    root_strain, tip_accel
        Root surface strain (dimensionless) and tip acceleration (m/s^2), or ``None``.
    source
        Where the record came from (a file name, or a description).
    comments
        The comment lines of the file (without ``#``).
    """

    t: NDArray[np.float64]
    supply_freq: NDArray[np.float64]
    slider_pos: NDArray[np.float64]
    root_strain: NDArray[np.float64] | None = None
    tip_accel: NDArray[np.float64] | None = None
    source: str = "record"
    comments: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        _check_record(self)

    @property
    def dt(self) -> float:
        """Sample interval, s."""
        return float(self.t[1] - self.t[0])

    @property
    def duration(self) -> float:
        """Length of the record, s."""
        return float(self.t[-1] - self.t[0])

    def channels(self) -> list[str]:
        """The measured output channels present: ``root_strain`` and/or ``tip_accel``."""
        return [k for k in ("root_strain", "tip_accel") if getattr(self, k) is not None]

    def without(self, channel: str) -> Record:
        """The same record with one output channel left out (``root_strain`` or ``tip_accel``)."""
        if channel not in ("root_strain", "tip_accel"):
            raise ParameterError(f"channel = {channel!r} is not root_strain or tip_accel")
        values = {k: getattr(self, k) for k in ("t", "supply_freq", "slider_pos", "root_strain",
                                                "tip_accel")}
        values[channel] = None
        return Record(**values, source=f"{self.source} without {channel}",
                      comments=self.comments)


def _check_record(record: Record) -> None:
    where = record.source
    arrays = {"t": record.t, "supply_freq": record.supply_freq, "slider_pos": record.slider_pos,
              "root_strain": record.root_strain, "tip_accel": record.tip_accel}
    n = None
    for name, values in arrays.items():
        if values is None:
            continue
        values = np.asarray(values)
        if values.ndim != 1:
            raise ParameterError(f"{where}: column {COLUMNS[name]} is not one value per sample")
        if n is None:
            n = len(values)
        elif len(values) != n:
            raise ParameterError(f"{where}: column {COLUMNS[name]} has {len(values)} samples, "
                                 f"{COLUMNS['t']} has {n}")
        bad = np.flatnonzero(~np.isfinite(values))
        if len(bad):
            raise ParameterError(f"{where}: {COLUMNS[name]} is not finite at sample {bad[0]} "
                                 f"(t = {record.t[bad[0]]:g} s): remove or repair that row")
    if record.root_strain is None and record.tip_accel is None:
        raise ParameterError(f"{where}: neither {COLUMNS['root_strain']} nor "
                             f"{COLUMNS['tip_accel']}: a record needs at least one of them")
    if n is None or n < 3:
        raise ParameterError(f"{where}: {n or 0} samples: a record needs many more")
    if n > MAX_RECORD_SAMPLES:
        raise ParameterError(f"{where}: {n} samples, at most {MAX_RECORD_SAMPLES} allowed")
    steps = np.diff(record.t)
    if np.any(steps <= 0):
        k = int(np.flatnonzero(steps <= 0)[0])
        raise ParameterError(f"{where}: {COLUMNS['t']} is not increasing at sample {k + 1} "
                             f"({record.t[k]:g} s then {record.t[k + 1]:g} s)")
    dt = (record.t[-1] - record.t[0]) / (n - 1)
    worst = float(np.max(np.abs(steps - dt)))
    if worst > 1e-3 * dt + 1e-9:
        k = int(np.argmax(np.abs(steps - dt)))
        raise ParameterError(f"{where}: {COLUMNS['t']} is not uniform: step {steps[k]:g} s at "
                             f"sample {k + 1} against {dt:g} s on average (resample the record)")
    rate = 1.0 / dt
    low, high = RATE_RANGE_HZ
    if not low * (1 - 1e-6) <= rate <= high * (1 + 1e-6):
        raise ParameterError(f"{where}: sampled at {rate:.6g} Hz: allowed {low:g} to {high:g} Hz")
    if record.t[-1] - record.t[0] < 0.1:
        raise ParameterError(f"{where}: {record.t[-1] - record.t[0]:.3g} s long: a record needs "
                             "at least one first-mode period")


def read_record(path: str | Path) -> Record:
    """Read a record file (module docstring), checking it; ``ParameterError`` names the problem."""
    source = str(path)
    text = read_user_text(source, option="--data", max_bytes=MAX_RECORD_BYTES,
                          kind="a CSV record",
                          too_large=f"a record has at most {MAX_RECORD_SAMPLES} rows")
    comments: list[str] = []
    lines = iter(text.splitlines())
    header_line = None
    for line in lines:
        if line.startswith("#"):
            comments.append(line[1:].strip())
        elif line.strip():
            header_line = line
            break
    if header_line is None:
        raise ParameterError(f"{source}: no header line (t_s,supply_freq_hz,...)")
    if '"' in text:
        line = 1 + text[:text.index('"')].count("\n")
        raise ParameterError(f"{source}: line {line} holds a quote: a record's values are plain "
                             "numbers separated by commas")
    header = [h.strip() for h in next(csv.reader([header_line]))]
    missing = [c for c in ("t_s", "supply_freq_hz", "slider_pos_m") if c not in header]
    if missing:
        raise ParameterError(f"{source}: missing required column(s) {', '.join(missing)} "
                             f"(header: {', '.join(header)}; docs/identification.md)")
    rows = []
    try:
        numbered = list(enumerate(csv.reader(lines), start=len(comments) + 2))
    except csv.Error as exc:  # a field over the csv module's limit (128 kB)
        raise ParameterError(f"{source}: not a record's CSV ({exc}): its values are plain "
                             "numbers separated by commas") from None
    for number, row in numbered:
        if not row or (len(row) == 1 and not row[0].strip()):
            continue
        if len(rows) >= MAX_RECORD_SAMPLES:
            raise ParameterError(f"{source}: more than {MAX_RECORD_SAMPLES} rows")
        if len(row) < len(header):
            raise ParameterError(f"{source}: line {number} has {len(row)} values, the header "
                                 f"{len(header)}")
        try:
            rows.append([float(v) for v in row[:len(header)]])
        except ValueError:
            raise ParameterError(f"{source}: line {number} holds a value that is not a number: "
                                 f"{','.join(row)[:80]}") from None
    if not rows:
        raise ParameterError(f"{source}: no data rows")
    data = np.array(rows)
    column = {name: data[:, i] for i, name in enumerate(header)}
    return Record(t=column["t_s"], supply_freq=column["supply_freq_hz"],
                  slider_pos=column["slider_pos_m"], root_strain=column.get("root_strain"),
                  tip_accel=column.get("tip_accel_m_s2"), source=source,
                  comments=tuple(comments))


def write_record(path: str | Path, record: Record) -> Path:
    """Write ``record`` as a record file (its comments first); returns the path."""
    path = Path(path)
    names = ["t", "supply_freq", "slider_pos", *record.channels()]
    data = np.column_stack([getattr(record, k) for k in names])
    lines = [f"# {c}" for c in record.comments]
    lines.append(",".join(COLUMNS[k] for k in names))
    body = "\n".join(",".join(f"{v:.12g}" for v in row) for row in data)
    path.write_text("\n".join(lines) + "\n" + body + "\n", encoding="utf-8")
    return path


def record_from_result(result: ClosedLoopResult, *, comments: tuple[str, ...] = (),
                       channels: tuple[str, ...] = ("root_strain", "tip_accel")) -> Record:
    """A record of a simulated run: the recorder's channels on the run's internal grid (1 kHz at
    the default 1 ms step), the command as sent to the drive (held between controller samples)."""
    s = result.series
    strain = s["meas_root_strain"] if "root_strain" in channels else None
    accel = s.get("meas_tip_accel") if "tip_accel" in channels else None
    rate = 1.0 / (s["t"][1] - s["t"][0])
    notes = (f"simulated run of {result.name!r} at {rate:.6g} Hz", *comments)
    return Record(t=s["t"].copy(), supply_freq=s["command"].copy(),
                  slider_pos=s["meas_slider_pos"].copy(), root_strain=strain, tip_accel=accel,
                  source=f"simulated {result.name}", comments=notes)


def first_mode_period_check(record: Record, first_mode_hz: float) -> None:
    """Refuse a record shorter than one period of the design's first mode (40 % low: the band the
    identification is asked to cover)."""
    period = 1.0 / (0.6 * first_mode_hz)
    if record.duration < period:
        raise ParameterError(f"{record.source}: {record.duration:.3g} s long, shorter than one "
                             f"first-mode period ({period:.3g} s at 0.6 x {first_mode_hz:.3g} Hz)")
