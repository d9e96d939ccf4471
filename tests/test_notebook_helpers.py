"""Notebook parameter validation names the parameter, the value and what is allowed."""
import json

import pytest

from darom.results.notebook import ParameterError, save_numbers, validate


def test_validate_accepts_good_parameters_and_returns_them():
    params = dict(PRESET="smoke", JOBS=2, RATE=0.5)
    assert validate(params, {"PRESET": str, "JOBS": int, "RATE": (int, float)}, {"PRESET": ["smoke", "quick"]},
                    positive=["JOBS"]) == params


@pytest.mark.parametrize("params,match", [
    (dict(PRESET="smoke", JOBS="two"), "JOBS must be int, got str 'two'"),
    (dict(PRESET="smoke", JOBS=True), "JOBS must be int, got bool"),
    (dict(PRESET="laptop", JOBS=1), "PRESET='laptop' is not allowed; choose one of: smoke, quick"),
    (dict(PRESET="smoke", JOBS=0), "JOBS must be positive"),
])
def test_validate_rejects_bad_parameters(params, match):
    with pytest.raises(ParameterError, match=match):
        validate(params, {"PRESET": str, "JOBS": int}, {"PRESET": ["smoke", "quick"]}, positive=["JOBS"])


def test_save_numbers_writes_json(tmp_path):
    path = save_numbers(tmp_path / "n.json", {"a": 1.5})
    assert json.loads(path.read_text()) == {"a": 1.5}


def test_an_optional_folder_may_be_empty_but_not_uncreatable(tmp_path):
    types = dict(ARCHIVE_DIR=str)
    assert validate(dict(ARCHIVE_DIR=""), types, optional_dirs=["ARCHIVE_DIR"]) == {"ARCHIVE_DIR": ""}
    assert validate(dict(ARCHIVE_DIR=str(tmp_path / "a")), types, optional_dirs=["ARCHIVE_DIR"])
    with pytest.raises(ParameterError, match="parameter ARCHIVE_DIR"):
        validate(dict(ARCHIVE_DIR="/dev/null/archive"), types, optional_dirs=["ARCHIVE_DIR"])
