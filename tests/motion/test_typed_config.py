"""The typed-config dict round trip (semoco_motion.typed_config) on a tiny nested config."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import pytest

from semoco_motion.errors import MotionInputError
from semoco_motion.typed_config import config_from_dict, config_to_dict

FMT = "test-config/1"


@dataclass(frozen=True)
class Weights:
    a: float = 1.0
    b: float = 0.5


@dataclass(frozen=True)
class Config:
    width: int = 16
    levels: tuple[int, ...] = (0, 2)
    weights: Weights = field(default_factory=Weights)


def test_round_trip_through_json():
    cfg = Config(width=32, levels=(1, 3), weights=Weights(a=2.0))
    data = json.loads(json.dumps(config_to_dict(cfg, FMT)))
    assert data == {"format": FMT, "width": 32, "levels": [1, 3], "weights": {"a": 2.0, "b": 0.5}}
    back = config_from_dict(Config, data, "cfg.json", FMT)
    assert back == cfg and isinstance(back.levels, tuple) and isinstance(back.weights, Weights)
    assert config_from_dict(Config, {"weights": {"b": 3}}, "cfg.json", FMT) == Config(weights=Weights(b=3.0))


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"depth": 2}, r"cfg.json: unknown config keys \['depth'\]"),
        ({"weights": {"c": 1}}, r"cfg.json: unknown config keys \['weights.c'\]"),
        ({"weights": 3}, "cfg.json: weights must be a mapping"),
        ({"format": "other/1"}, "cfg.json: config format 'other/1'"),
    ],
)
def test_refusals_name_the_source(data, message):
    with pytest.raises(MotionInputError, match=message):
        config_from_dict(Config, data, "cfg.json", FMT)
