"""The one JSON sanitiser: strict JSON out of NumPy, tuples, non-finite floats."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from ground_station.jsonable import finite_or_none, jsonable


def test_numpy_tuples_keys_and_non_finite_values_become_strict_json():
    value = {"a": np.float32(1.5), 2: np.array([[1.0, np.nan]]), "t": (np.int64(3), np.bool_(True)),
             "x": float("-inf"), "s": "text", "n": None}
    out = jsonable(value)
    assert out == {"a": 1.5, "2": [[1.0, None]], "t": [3, True], "x": None, "s": "text",
                   "n": None}
    assert type(out["t"][0]) is int and type(out["t"][1]) is bool
    json.dumps(out, allow_nan=False)  # raises on anything left non-strict


def test_unknown_objects_pass_or_go_through_default():
    marker = object()
    assert jsonable([marker])[0] is marker
    assert jsonable([marker], default=lambda o: "obj") == ["obj"]


def test_finite_or_none():
    assert finite_or_none(np.float32(2.0)) == 2.0 and type(finite_or_none(np.float32(2))) is float
    assert finite_or_none(None) is None and finite_or_none(float("nan")) is None
    assert finite_or_none(np.inf) is None


def test_importing_it_does_not_import_numpy():
    code = "import sys, ground_station.jsonable; print('numpy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
