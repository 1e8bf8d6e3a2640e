"""run_cli: the one error contract of every console script."""

from __future__ import annotations

import pytest

from semoco_motion.errors import MotionInputError, run_cli, user_error_message


def test_a_user_error_exits_2_with_one_line(capsys):
    def bad() -> int:
        raise MotionInputError("data/x.npz: not a motion file")

    assert run_cli("semoco-test", bad) == 2
    assert capsys.readouterr().err == "semoco-test: error: data/x.npz: not a motion file\n"


def test_file_errors_are_user_errors_naming_the_path(capsys):
    def missing() -> int:
        open("/nonexistent/file.txt")
        return 0

    assert run_cli("p", missing) == 2
    assert capsys.readouterr().err == "p: error: /nonexistent/file.txt: No such file or directory\n"


def test_internal_errors_keep_their_traceback_and_status_passes_through():
    def broken() -> int:
        raise KeyError("a bug")

    with pytest.raises(KeyError):
        run_cli("p", broken)
    assert run_cli("p", lambda a, b: a + b, 1, 2) == 3
    assert run_cli("p", lambda: None) == 0


def test_an_error_re_raised_from_a_dataloader_worker_keeps_only_its_message():
    # torch's ExceptionWrapper builds the exception again from the worker's formatted traceback
    wrapped = MotionInputError(
        "Caught DamagedShardError in DataLoader worker process 0.\nOriginal Traceback (most recent call last):\n"
        '  File "x.py", line 1, in f\n    raise e\n'
        "semoco_motion.corpus.shards.DamagedShardError: c/train/shard-000000.tar: truncated after member k.json\n"
    )
    assert user_error_message(wrapped) == "c/train/shard-000000.tar: truncated after member k.json"
    assert user_error_message(ValueError("not ours")) is None
