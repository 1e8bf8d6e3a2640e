"""The plain-JSON round trip of a frozen dataclass config (the codec's, the generator's).

:func:`config_to_dict` writes a config as a dictionary of JSON types, tagged with its format;
:func:`config_from_dict` reads one back: the format must match, a key the dataclass does not have
is a user error naming where the dictionary came from, a missing key takes the field's default,
nested dataclass fields are rebuilt from their dictionaries and tuple fields from lists::

    data = config_to_dict(cfg, "semoco-codec-config/1")        # {"format": ..., "width": 512, ...}
    cfg2 = config_from_dict(CodecConfig, data, "run/config.json", "semoco-codec-config/1")
"""

from __future__ import annotations

import dataclasses
import typing
from collections.abc import Mapping
from typing import Any, TypeVar

from semoco_motion.errors import MotionInputError

__all__ = ["config_from_dict", "config_to_dict"]

T = TypeVar("T")


def _plain(value: Any) -> Any:
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    return value


def config_to_dict(cfg: Any, fmt: str | None = None) -> dict[str, Any]:
    """``cfg`` (a dataclass instance) as JSON types: nested dataclasses as dictionaries, tuples as lists.

    ``fmt``, when given, is stored first under ``"format"`` for :func:`config_from_dict` to check.
    """
    if not (dataclasses.is_dataclass(cfg) and not isinstance(cfg, type)):
        raise TypeError(f"config_to_dict needs a dataclass instance, got {type(cfg).__name__}")
    out: dict[str, Any] = {} if fmt is None else {"format": fmt}
    out.update(_plain(cfg))
    return out


def _coerce(hint: Any, value: Any, source: str, key: str) -> Any:
    """``value`` of a field annotated ``hint``: a nested dataclass rebuilt, a tuple from a list, an
    integer as a float where the field is a float."""
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        if isinstance(value, hint):
            return value
        if not isinstance(value, Mapping):
            raise MotionInputError(f"{source}: {key} must be a mapping, got {type(value).__name__}")
        return config_from_dict(hint, value, source, prefix=f"{key}.")
    if hint is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if typing.get_origin(hint) is tuple and isinstance(value, list | tuple):
        args = typing.get_args(hint)
        item = args[0] if len(args) == 2 and args[1] is Ellipsis else None
        if item in (int, float):
            return tuple(item(v) for v in value)
        return tuple(value)
    return value


def config_from_dict(
    cls: type[T], data: Mapping[str, Any], source: str, fmt: str | None = None, *, prefix: str = ""
) -> T:
    """Rebuild ``cls`` from :func:`config_to_dict` output; missing keys take the fields' defaults.

    Args:
        cls: the dataclass.
        data: the dictionary (a ``"format"`` entry is checked against ``fmt`` when ``fmt`` is given).
        source: where ``data`` came from (a file, "the checkpoint"), named in every error.
        fmt: the format this code reads.
        prefix: the dotted path of a nested config inside the outer one, for messages.

    Raises:
        MotionInputError: another format, a key ``cls`` does not have (the known keys listed), or
            a nested config that is not a mapping.
    """
    data = dict(data)
    if fmt is not None and (found := data.pop("format", fmt)) != fmt:
        raise MotionInputError(f"{source}: config format {found!r}; this code reads {fmt!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise MotionInputError(
            f"{source}: unknown config keys {[prefix + k for k in unknown]}; known: {sorted(fields)}"
        )
    hints = typing.get_type_hints(cls)
    return cls(**{k: _coerce(hints.get(k), v, source, prefix + k) for k, v in data.items()})
