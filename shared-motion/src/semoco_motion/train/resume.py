"""Exact resume of a Lightning training: every rank's random state and every reader's data position.

The Lightning checkpoint holds the weights, optimiser and schedule; a module adds every rank's
random-number state (:func:`rng_state`, gathered with
:func:`~semoco_motion.distributed.gather_objects`) and a data module the position of every reader
(:func:`data_position_state`, :func:`restore_data_position`). The checkpoint keys written here are
part of the checkpoint formats of both the codec and the generator: changing them breaks resuming
older runs.
"""

from __future__ import annotations

import random
import warnings
from typing import Any

import torch

from semoco_motion.distributed import gather_objects, node_rank_world

__all__ = [
    "data_position_state",
    "restore_data_position",
    "rng_state",
    "set_rng_state",
    "stream_position",
    "this_rank_rng",
]


def rng_state() -> dict[str, Any]:
    """This process's random-number state: torch (CPU, and CUDA once initialised) and Python's."""
    state: dict[str, Any] = {"torch": torch.get_rng_state(), "python": random.getstate()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["cuda"] = torch.cuda.get_rng_state()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Restore a :func:`rng_state` (its CUDA part only where CUDA is available)."""
    torch.set_rng_state(state["torch"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state(state["cuda"])


def this_rank_rng(states: list[dict[str, Any]] | None) -> dict[str, Any] | None:
    """This rank's entry of a checkpoint's gathered :func:`rng_state` list (None where it has none)."""
    if not states:
        return None
    rank, _ = node_rank_world()
    return states[rank] if rank < len(states) else None


def stream_position(batch: Any, trainer: Any) -> tuple[int, tuple[int, ...]] | None:
    """``(worker, position)`` from the ``stream`` tag of a training batch, None for any other batch.

    A resumable stream tags each batch ``stream = [worker, *position]``; validation
    and sanity-check batches do not move the training position.
    """
    if (
        isinstance(batch, dict)
        and "stream" in batch
        and trainer is not None
        and trainer.training
        and not trainer.sanity_checking
    ):
        worker, *position = (int(v) for v in batch["stream"].tolist())
        return worker, tuple(position)
    return None


def data_position_state(
    fmt: str,
    positions: dict[int, tuple[int, ...]],
    batches: int,
    batch_size: int,
    num_workers: int,
    **extra: Any,
) -> dict[str, Any]:
    """A data module's ``state_dict``: the reader positions of every rank and worker.

    Collective under DDP (all ranks call it). ``positions`` is this process's
    ``{worker: position}``; ``extra`` entries (e.g. the ids of the data's codec)
    are stored beside them for :meth:`load_state_dict` to check.
    """
    rank, world = node_rank_world()
    local = {"rank": rank, "positions": {str(w): list(p) for w, p in positions.items()}}
    ranks = gather_objects(local)
    return {
        "format": fmt,
        "batch_size": batch_size,
        "num_workers": num_workers,
        "world_size": world,
        "batches": batches,
        **extra,
        "positions": {str(r["rank"]): r["positions"] for r in ranks},
    }


def restore_data_position(
    state_dict: dict[str, Any], batch_size: int, num_workers: int, width: int
) -> tuple[int, dict[int, tuple[int, ...]]]:
    """``(batches, {worker: position})`` of this rank from a :func:`data_position_state`.

    The same layout of readers (world size, workers, batch size) continues
    exactly where the checkpoint stopped. Any other layout has no exact
    continuation: every reader starts a fresh epoch after the last one any
    reader was in (positions ``(epoch, 0, ...)`` of ``width`` fields), with a warning.
    """
    rank, world = node_rank_world()
    batches = int(state_dict.get("batches", 0))
    mine = {int(w): tuple(int(v) for v in p) for w, p in state_dict["positions"].get(str(rank), {}).items()}
    same = (
        int(state_dict["world_size"]) == world
        and int(state_dict["num_workers"]) == num_workers
        and int(state_dict["batch_size"]) == batch_size
    )
    if same:
        return batches, mine
    last = max((int(p[0]) for ranks in state_dict["positions"].values() for p in ranks.values()), default=-1)
    warnings.warn(
        f"resuming with world size {world}, {num_workers} workers, batch {batch_size} "
        f"(checkpoint: {state_dict['world_size']}, {state_dict['num_workers']}, {state_dict['batch_size']}): "
        f"the data stream restarts at epoch {last + 1}, not at the exact position",
        stacklevel=3,
    )
    return batches, {w: (last + 1,) + (0,) * (width - 1) for w in range(max(1, num_workers))}
