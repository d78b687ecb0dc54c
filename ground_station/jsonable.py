"""Values made strict JSON: the one sanitiser of everything the ground station prints or saves.

``--json`` output is one strict JSON document (``json.dumps(..., allow_nan=False)``):
NumPy arrays and scalars become lists and Python numbers, tuples lists, dict keys
strings, and every non-finite float ``null``. This module is the only place that
decides that (and imports no NumPy, so commands that print without computing stay
quick), so every command's JSON, the telemetry lines and the checkpoints agree.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

__all__ = ["finite_or_none", "jsonable"]


def finite_or_none(x: float | None) -> float | None:
    """``float(x)``, or None when ``x`` is None, NaN or infinite."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def jsonable(value: Any, default: Callable[[Any], Any] | None = None) -> Any:
    """``value`` with every part JSON can carry strictly.

    Parameters
    ----------
    value : object
        Dicts, lists, tuples, NumPy arrays and scalars, numbers, strings, None, nested.
    default : callable, optional
        Applied to anything else (e.g. ``str`` for checkpoint metadata); without it such
        values are left as they are (``json.dumps`` then says what it cannot encode).

    Returns
    -------
    object
        Dict keys as strings, arrays and tuples as lists, NumPy scalars as Python ones,
        non-finite floats as None.
    """
    if isinstance(value, dict):
        return {str(k): jsonable(v, default) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [jsonable(v, default) for v in value]
    if type(value).__module__ == "numpy":  # arrays and scalars; no numpy import needed here
        return jsonable(value.tolist(), default)
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, bool | int | str):
        return value
    return default(value) if default is not None else value
