"""The planners' memory checkpoint: atomic JSON in the run directory, refused when malformed."""

import json
import os

import pytest

from scanbot_common.core.policy_memory import JsonCheckpoint, float_rows, optional_row


def test_round_trip_and_disabled(tmp_path):
    ck = JsonCheckpoint(str(tmp_path), "p.json")
    assert ck.read() is None  # nothing written yet
    assert ck.write({"a": [[1.0, 2.0]]})
    assert json.loads((tmp_path / "checkpoint" / "p.json").read_text()) == {"a": [[1.0, 2.0]]}
    assert ck.read() == {"a": [[1.0, 2.0]]}
    assert [p.name for p in (tmp_path / "checkpoint").iterdir()] == ["p.json"]  # no temp left
    ck.write({"policy": "greedy", "memory": {}})
    assert ck.read_for("greedy") == {"policy": "greedy", "memory": {}}
    with pytest.raises(ValueError, match="'greedy', this node runs 'learned'"):
        ck.read_for("learned")
    ck.delete()
    assert ck.read() is None and ck.read_for("greedy") is None
    off = JsonCheckpoint("", "p.json")
    assert off.path is None and not off.write({"a": 1}) and off.read() is None
    off.delete()


def test_refuses_non_objects_nan_and_symlinks(tmp_path):
    ck = JsonCheckpoint(str(tmp_path), "p.json")
    ck.write({})
    ck.path.write_text("[1, 2]")
    with pytest.raises(ValueError, match="JSON object"):
        ck.read()
    ck.path.write_text("{torn")
    with pytest.raises(ValueError):
        ck.read()
    with pytest.raises(ValueError):
        ck.write({"x": float("nan")})  # not valid JSON: never written
    ck.path.unlink()
    os.symlink(tmp_path / "elsewhere.json", ck.path)
    with pytest.raises(ValueError, match="symlink"):
        ck.write({"a": 1})
    assert not (tmp_path / "elsewhere.json").exists()
    errors = []
    assert not ck.try_write({"a": 1}, errors.append)  # the symlink again: refused, reported
    assert len(errors) == 1 and "not written" in errors[0] and "symlink" in errors[0]
    with pytest.raises(ValueError, match="plain name"):
        JsonCheckpoint(str(tmp_path), "../x.json")


def test_float_rows_and_optional_row():
    assert float_rows({"v": [[1, 2.5], (3, 4)]}, "v", 2) == [(1.0, 2.5), (3.0, 4.0)]
    assert float_rows({"v": []}, "v", 3) == []
    for bad in (None, [], {"w": []}, {"v": 3}, {"v": [[1, 2, 3]]}, {"v": [[1, None]]},
                {"v": [[1, float("inf")]]}, {"v": [[False, 1]]}, {"v": ["ab"]}):  # fmt: skip
        with pytest.raises(ValueError, match="'v'|v\\["):
            float_rows(bad, "v", 2)
    assert optional_row({"g": None}, "g", 2) is None
    assert optional_row({"g": [1, 2]}, "g", 2) == (1.0, 2.0)
    with pytest.raises(ValueError, match="missing"):
        optional_row({}, "g", 2)
    with pytest.raises(ValueError):
        optional_row({"g": [1]}, "g", 2)
