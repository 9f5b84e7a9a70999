"""C source text the exports share: constant arrays of the tables a controller reads."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["c_array", "c_values"]


def c_values(flat: np.ndarray, fmt: str = "{:.17g}") -> str:
    """Values separated by commas, six to a line (``%.17g``: a double read back to the bit)."""
    return ",\n    ".join(", ".join(fmt.format(v) for v in flat[i:i + 6])
                          for i in range(0, len(flat), 6))


def c_array(name: str, values: Any, ctype: str, *, nested: bool = False) -> str:
    """A ``static const`` array of ``ctype`` (``"int"``, or a real type such as ``"real"``):
    flattened, one level of braces (index it by hand), or with ``nested`` one level of braces per
    dimension (``-Wextra`` asks for them on a 2-D array)."""
    array = np.asarray(values)
    if ctype == "int":
        array = array.astype(np.int64)
        fmt = "{:d}"
    else:
        array = array.astype(float)
        fmt = "{:.17g}"
    if nested and array.ndim > 1:
        shape = "".join(f"[{d}]" for d in array.shape)
        body = ",\n    ".join("{" + c_values(row, fmt) + "}" for row in array)
        return f"static const {ctype} {name}{shape} = {{\n    {body}\n}};\n"
    flat = array.ravel()
    if nested:  # one dimension: its own size
        return f"static const {ctype} {name}[{len(flat)}] = {{\n    {c_values(flat, fmt)}\n}};\n"
    return (f"static const {ctype} {name}[{max(1, len(flat))}] = "
            f"{{\n    {c_values(flat, fmt) or '0'}\n}};\n")
