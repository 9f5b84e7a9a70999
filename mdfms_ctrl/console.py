"""Output for people at a terminal: numbers in engineering notation, and progress bars.

The command line prints rounded values with SI prefixes (``8.46 um``, ``197 GPa``) where a person
reads them; JSON keeps full precision. Long runs show a progress bar on standard error, drawn by
tqdm (a well-kept library: rates, remaining time and terminal widths are its business), and only
when standard error is a terminal and no JSON was asked for.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable
from typing import Any

__all__ = ["UNIT_SUFFIXES", "eng", "progress_bar", "unit_of_key"]

_PREFIXES = {-15: "f", -12: "p", -9: "n", -6: "u", -3: "m", 0: "", 3: "k", 6: "M", 9: "G",
             12: "T"}

PREFIXABLE = {"m", "s", "Pa", "Hz", "W", "N"}
"""Units that take an SI prefix here (a compound unit such as kg/m^3 is printed plainly)."""

UNIT_SUFFIXES = {"_m": "m", "_s": "s", "_n_m": "N m", "_rad_s": "rad/s", "_hz": "Hz", "_pa": "Pa",
                 "_kg": "kg", "_m_s": "m/s", "_m_s2": "m/s^2", "_pct": "%"}
"""Suffixes of the toolbox's JSON keys and the units they stand for."""


def unit_of_key(key: str) -> str:
    """The unit a JSON key's suffix names (``residual_vibration_m`` -> ``m``), or ``""``."""
    for suffix in sorted(UNIT_SUFFIXES, key=len, reverse=True):
        if key.endswith(suffix):
            return UNIT_SUFFIXES[suffix]
    return ""


def eng(value: Any, unit: str = "", digits: int = 3) -> str:
    """``value`` rounded to ``digits`` significant figures with an SI prefix: ``8.46 um``.

    Units outside :data:`PREFIXABLE` (``%``, ``rad/s``, ``N m``, ``kg``, ``kg/m^3``...) and seconds
    above one are printed plainly in ``%g``; ``None`` prints as ``never``; booleans and text as
    they are.
    """
    if value is None:
        return "never"
    if isinstance(value, bool) or not isinstance(value, int | float):
        return str(value)
    if not math.isfinite(value):
        return f"{value}"
    if unit == "s" and abs(value) >= 1:
        digits = max(digits, 4)  # a move's times matter to the millisecond
    plain = unit not in PREFIXABLE or (unit == "s" and abs(value) >= 1)
    if plain or value == 0:
        text = f"{value:.{digits}g}"
        return f"{text} {unit}".rstrip()
    exponent = 3 * math.floor(math.log10(abs(value)) / 3)
    exponent = min(max(exponent, -15), 12)
    scaled = value / 10**exponent
    text = f"{scaled:.{digits}g}"
    if abs(float(text)) >= 1000 and exponent < 12:  # 999.6 rounds up to the next prefix
        exponent += 3
        text = f"{value / 10**exponent:.{digits}g}"
    return f"{text} {_PREFIXES[exponent]}{unit}".rstrip()


def progress_bar(label: str, *, enabled: bool = True) -> Callable[[int, int], None] | None:
    """A ``progress(done, total)`` callback drawing a tqdm bar on standard error, or ``None``
    when disabled or when standard error is not a terminal (so pipes and CI logs stay clean)."""
    if not enabled or not sys.stderr.isatty():
        return None
    from tqdm import tqdm

    state: dict[str, Any] = {}

    def update(done: int, total: int) -> None:
        bar = state.get("bar")
        if bar is None or bar.total != total:
            if bar is not None:
                bar.close()
            bar = state["bar"] = tqdm(total=total, desc=label, file=sys.stderr, leave=False,
                                      dynamic_ncols=True)
        bar.update(done - bar.n)
        if done >= total:
            bar.close()
            state.pop("bar", None)

    return update
