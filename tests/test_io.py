"""JSON output: NumPy values, non-finite numbers and atomic writes."""

from __future__ import annotations

import json

import numpy as np
import pytest

from isci.io import to_json_text, write_json


def test_numpy_and_non_finite_values():
    d = json.loads(to_json_text({"a": np.arange(3), "b": np.float32(1.5), "c": float("nan"), "d": [np.inf, 2],
                                 "e": np.bool_(True), "f": np.int64(7)}))
    assert d == {"a": [0, 1, 2], "b": 1.5, "c": None, "d": [None, 2], "e": True, "f": 7}


def test_write_is_atomic(tmp_path):
    f = tmp_path / "x" / "r.json"
    write_json(f, {"v": 1})
    assert json.loads(f.read_text()) == {"v": 1}
    # a value that cannot be serialised fails before the old file is touched, leaving no temp file
    with pytest.raises(TypeError):
        write_json(f, {"v": object()})
    assert json.loads(f.read_text()) == {"v": 1}
    assert [p.name for p in f.parent.iterdir()] == ["r.json"]
