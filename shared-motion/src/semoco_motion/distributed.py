"""Where this process stands in a torch.distributed run: its rank, the world size, and a gather.

Both the corpus reader (which shards a rank reads) and the training's exact resume (whose random
state and data position a rank stores) ask this, outside a distributed run as well.
"""

from __future__ import annotations

from typing import Any

import torch

__all__ = ["gather_objects", "node_rank_world"]


def node_rank_world() -> tuple[int, int]:
    """``(rank, world size)`` of torch.distributed when initialised, else ``(0, 1)``."""
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return 0, 1


def gather_objects(obj: Any) -> list[Any]:
    """``obj`` of every rank (a one-element list outside distributed runs); collective under DDP."""
    _, world = node_rank_world()
    if world == 1:
        return [obj]
    out: list[Any] = [None] * world
    torch.distributed.all_gather_object(out, obj)
    return out
