"""The one place that prints benchmark figures, so every bench script reads alike.

Text: one line per figure, ``bench: NAME = VALUE UNIT`` (names stable over time,
docs/contract.md). ``--json``: one object ``{NAME: {"value": V, "unit": U}}``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Mapping

__all__ = ["best_seconds", "report", "with_units"]


def best_seconds(run: Callable[..., object], repeats: int,
                 prepare: Callable[[], tuple] = tuple) -> float:
    """Fewest wall seconds of ``run(*prepare())`` over ``repeats`` calls.

    ``prepare`` (fresh state for each call) is not timed; the best rather than
    the mean, so a run disturbed by the other processes on the box does not count.
    """
    best = float("inf")
    for _ in range(repeats):
        args = prepare()
        t0 = time.perf_counter()
        run(*args)
        best = min(best, time.perf_counter() - t0)
    return best


def with_units(figures: Mapping[str, float], units: Mapping[str, str]) -> dict[str, tuple]:
    """Pair each figure with its unit; a figure without a unit is a bug in the script."""
    missing = set(figures) - set(units)
    if missing:
        raise KeyError(f"no unit for figures {sorted(missing)}")
    return {name: (value, units[name]) for name, value in figures.items()}


def report(figures: Mapping[str, tuple[float, str]], as_json: bool = False) -> None:
    """Print ``figures`` (name -> (value, unit)) as text lines or as one JSON object."""
    if as_json:
        print(json.dumps({k: {"value": v, "unit": u} for k, (v, u) in figures.items()}))
    else:
        for name, (value, unit) in figures.items():
            print(f"bench: {name} = {value:.4g} {unit}")
