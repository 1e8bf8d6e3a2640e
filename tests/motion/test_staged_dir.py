"""semoco_motion.atomic.staged_dir: an output folder gets a command's files only when the command completes."""

from __future__ import annotations

import pytest

from semoco_motion.atomic import staged_dir


def test_files_arrive_on_success_and_the_staging_folder_goes(tmp_path):
    out = tmp_path / "out"
    with staged_dir(out) as staging:
        (staging / "a.txt").write_text("a")
        assert not out.exists()
    assert (out / "a.txt").read_text() == "a"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]


def test_an_error_leaves_the_output_as_it_was(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "a.txt").write_text("old")
    with pytest.raises(RuntimeError), staged_dir(out) as staging:
        (staging / "a.txt").write_text("new")
        raise RuntimeError("boom")
    assert (out / "a.txt").read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["out"]
