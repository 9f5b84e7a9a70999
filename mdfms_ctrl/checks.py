"""Argument checks shared by the library's functions: one message shape for every bad argument.

Every public function that takes a number checks it here, so that a NaN, an infinity, a string or a
value out of range is refused at the door with :class:`~mdfms_ctrl.errors.ParameterError` and one
line naming the argument, the value with its unit and the allowed range; numpy integer and float
scalars are accepted wherever a number is (``np.float64(0.2)`` is a distance like ``0.2``).
"""

from __future__ import annotations

import math
import numbers
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .errors import ParameterError

__all__ = ["check_array", "check_integer", "check_number", "range_text", "read_user_text"]


def range_text(low: float | None, high: float | None, unit: str = "", *, low_open: bool = False,
               high_open: bool = False) -> str:
    """An interval in the notation of the messages: ``(0, 0.1] s``."""
    left = "(" if low_open or low is None else "["
    right = ")" if high_open or high is None else "]"
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return f"{left}{lo}, {hi}{right}" + (f" {unit}" if unit and unit != "-" else "")


def _shown(value: Any, unit: str) -> str:
    text = f"{value:g}" if isinstance(value, float) else repr(value)
    return text + (f" {unit}" if unit and unit != "-" else "")


def check_number(name: str, value: Any, unit: str = "", *, low: float | None = None,
                 high: float | None = None, low_open: bool = False,
                 high_open: bool = False) -> float:
    """``value`` as a finite float within ``[low, high]`` (ends open where asked), or an error.

    Raises
    ------
    ParameterError
        For a non-number (``bool`` included), NaN, infinity or a value out of range.
    """
    allowed = range_text(low, high, unit, low_open=low_open, high_open=high_open)
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Real):
        raise ParameterError(f"{name} = {value!r} is not a number: allowed {allowed}")
    number = float(value)
    if not math.isfinite(number):
        raise ParameterError(f"{name} = {number} is not finite: allowed {allowed}")
    below = low is not None and (number < low or (low_open and number == low))
    above = high is not None and (number > high or (high_open and number == high))
    if below or above:
        raise ParameterError(f"{name} = {_shown(number, unit)} is outside the allowed range "
                             f"{allowed}")
    return number


def check_integer(name: str, value: Any, *, low: int | None = None, high: int | None = None,
                  unit: str = "") -> int:
    """``value`` as an int within ``[low, high]``: an integer type, not a float such as 5.0."""
    allowed = range_text(low, high, unit)
    if isinstance(value, bool | np.bool_) or not isinstance(value, numbers.Integral):
        raise ParameterError(f"{name} = {value!r} is not an integer: allowed integers in "
                             f"{allowed}")
    number = int(value)
    if (low is not None and number < low) or (high is not None and number > high):
        raise ParameterError(f"{name} = {_shown(number, unit)} is outside the allowed range "
                             f"{allowed}")
    return number


def check_array(name: str, value: Any, unit: str = "", *, max_size: int | None = None
                ) -> NDArray[np.float64]:
    """``value`` as a 1-D float array with only finite entries (and at most ``max_size``)."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} is not an array of numbers ({unit or 'dimensionless'})"
                             ) from None
    if array.ndim != 1 or array.size == 0:
        raise ParameterError(f"{name} must be a non-empty 1-D array, not of shape {array.shape}")
    if max_size is not None and array.size > max_size:
        raise ParameterError(f"{name} holds {array.size} samples: at most {max_size} allowed")
    if not np.all(np.isfinite(array)):
        bad = int(np.flatnonzero(~np.isfinite(array))[0])
        raise ParameterError(f"{name}[{bad}] = {array[bad]} is not finite ({unit or '-'})")
    return array


def read_user_text(path: str | Path, *, option: str, max_bytes: int, kind: str,
                   too_large: str = "") -> str:
    """The UTF-8 text of a file a user gave with ``option`` (a byte-order mark accepted): at most
    ``max_bytes``, no NUL byte (a binary file, ``/dev/zero``, is known by its first 64 kB, before
    the rest is read); ``kind`` names what the file should be (``"a CSV record"``), ``too_large``
    adds why a larger one is not one. :class:`~mdfms_ctrl.errors.ParameterError` names the file
    and the problem."""
    try:
        with open(path, "rb") as handle:
            data = handle.read(min(65536, max_bytes + 1))
            if b"\0" in data:
                raise ParameterError(f"{option} {path}: a binary file, not {kind}")
            data += handle.read(max_bytes + 1 - len(data))
    except OSError as exc:
        raise ParameterError(f"{option} {path}: cannot read the file ({exc.strerror})") from None
    if len(data) > max_bytes:
        raise ParameterError(f"{option} {path}: larger than {max_bytes} bytes, not {kind}"
                             + (f" ({too_large})" if too_large else ""))
    if b"\0" in data:
        raise ParameterError(f"{option} {path}: a binary file, not {kind}")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{option} {path}: not UTF-8 text (byte {exc.start} is "
                             f"0x{data[exc.start]:02x}; save the file as UTF-8)") from None
