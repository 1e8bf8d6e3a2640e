"""semoco_motion.atomic.read_json: JSON problems and a wrong ``format`` are user errors naming the file."""

from __future__ import annotations

import pytest

from semoco_motion.atomic import read_json
from semoco_motion.errors import MotionInputError


def test_format_is_checked_and_the_file_named(tmp_path):
    f = tmp_path / "meta.json"
    f.write_text('{"format": "thing/1", "x": 1}')
    assert read_json(f, fmt="thing/1")["x"] == 1
    with pytest.raises(MotionInputError, match=r"meta\.json: format 'thing/1', expected 'thing/2'"):
        read_json(f, fmt="thing/2")
    f.write_text("[1, 2]")
    with pytest.raises(MotionInputError, match=r"meta\.json: format 'list', expected 'thing/1'"):
        read_json(f, fmt="thing/1")
    assert read_json(f) == [1, 2]


def test_missing_and_invalid_files(tmp_path):
    with pytest.raises(MotionInputError, match="make it so"):
        read_json(tmp_path / "none.json", missing="make it so")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(MotionInputError, match=r"bad\.json: invalid JSON"):
        read_json(tmp_path / "bad.json", fmt="thing/1")
