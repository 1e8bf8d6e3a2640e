"""The shared exact-resume helpers (semoco_motion.train), used by the codec's and the generator's training."""

from __future__ import annotations

import random
from types import SimpleNamespace

import pytest
import torch

from semoco_motion.distributed import gather_objects
from semoco_motion.train.cli import merge_nested_dict_overrides
from semoco_motion.train.loop import unvalidated_tail, validation_loader
from semoco_motion.train.resume import (
    data_position_state,
    restore_data_position,
    rng_state,
    set_rng_state,
    stream_position,
    this_rank_rng,
)


def test_rng_state_round_trip():
    state = rng_state()
    expect = (torch.rand(3), random.random())
    set_rng_state(state)
    again = (torch.rand(3), random.random())
    assert torch.equal(expect[0], again[0]) and expect[1] == again[1]


def test_this_rank_rng_picks_rank_0_outside_distributed():
    assert this_rank_rng([{"r": 0}, {"r": 1}]) == {"r": 0}
    assert this_rank_rng([]) is None and this_rank_rng(None) is None


def test_gather_objects_outside_distributed_is_one_element():
    assert gather_objects({"a": 1}) == [{"a": 1}]


def test_stream_position_counts_training_batches_only():
    batch = {"stream": torch.tensor([1, 2, 5, 7])}
    train = SimpleNamespace(training=True, sanity_checking=False)
    assert stream_position(batch, train) == (1, (2, 5, 7))
    assert stream_position(batch, SimpleNamespace(training=False, sanity_checking=False)) is None
    assert stream_position(batch, SimpleNamespace(training=True, sanity_checking=True)) is None
    assert stream_position({"x": 1}, train) is None
    assert stream_position(batch, None) is None


def test_data_position_same_layout_continues_exactly():
    state = data_position_state("fmt/1", {0: (3, 40), 1: (2, 10)}, 9, 8, 2, codec_id="c")
    assert state["format"] == "fmt/1" and state["codec_id"] == "c" and state["world_size"] == 1
    assert state["positions"] == {"0": {"0": [3, 40], "1": [2, 10]}}
    assert restore_data_position(state, 8, 2, width=2) == (9, {0: (3, 40), 1: (2, 10)})


def test_data_position_other_layout_restarts_after_the_last_epoch():
    state = data_position_state("fmt/1", {0: (3, 4, 40), 1: (2, 1, 10)}, 9, 8, 2)
    with pytest.warns(UserWarning, match="restarts at epoch 4"):
        batches, mine = restore_data_position(state, 8, 3, width=3)
    assert batches == 9 and mine == {w: (4, 0, 0) for w in range(3)}


def test_unvalidated_tail_counts_the_steps_after_the_last_validation():
    assert unvalidated_tail(250, 100, None) == 50
    assert unvalidated_tail(300, 100, None) == 0
    # other schedules validate at epoch ends or not at all: nothing to count
    assert unvalidated_tail(250, 100, 1) == 0
    assert unvalidated_tail(250, 100, None, limit_val_batches=0) == 0
    assert unvalidated_tail(-1, 100, None) == 0
    assert unvalidated_tail(250, 0.5, None) == 0


def test_validation_loader_leaves_the_global_random_state_alone():
    # a plain DataLoader's iterator draws its base seed from the global generator, so a validation
    # pass would shift the training's later draws; the validation loader's draw is its own
    torch.manual_seed(0)
    state = torch.get_rng_state()
    assert [int(x) for x in validation_loader(range(4), batch_size=None)] == [0, 1, 2, 3]
    assert torch.equal(torch.get_rng_state(), state)
    list(torch.utils.data.DataLoader(range(4), batch_size=None))
    assert not torch.equal(torch.get_rng_state(), state)


def test_nested_dict_overrides_keep_the_rest_of_the_dictionary(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("model:\n  codec:\n    dropout: 0.0\n    loss: {root_rotation: 1.0, local_joints: 2.0}\n")
    loss = "model.codec.loss"
    out = merge_nested_dict_overrides(
        ["--config", str(cfg), "--model.codec.loss.local_joints", "3", "--x", "1"], loss
    )
    assert out == [
        "--config",
        str(cfg),
        '--model.codec.loss={"root_rotation": 1.0, "local_joints": 3}',
        "--x",
        "1",
    ]
    # two overrides build on each other; the = form; a whole dictionary given before resets the base
    out = merge_nested_dict_overrides(
        [
            "--config",
            str(cfg),
            "--model.codec.loss",
            "{a: 1}",
            "--model.codec.loss.b=2",
            "--model.codec.loss.c",
            "x",
        ],
        loss,
    )
    assert out[-2:] == [
        '--model.codec.loss={"a": 1, "b": 2}',
        '--model.codec.loss={"a": 1, "b": 2, "c": "x"}',
    ]
    out = merge_nested_dict_overrides(["--model.codec", "{loss: {a: 1}}", "--model.codec.loss.b", "2"], loss)
    assert out[-1] == '--model.codec.loss={"a": 1, "b": 2}'
    # nothing to merge into: the override alone; other arguments and unreadable files pass through
    assert merge_nested_dict_overrides(["--model.codec.loss.b", "2"], loss) == ['--model.codec.loss={"b": 2}']
    args = ["--config", str(tmp_path / "missing.yaml"), "--model.codec.dropout", "0.1"]
    assert merge_nested_dict_overrides(args, loss) == args
