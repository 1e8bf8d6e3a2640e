"""The generator's ``fit`` from packet shards served over HTTP (a loopback server the test starts
and stops) trains the same model, to the bit, as from the local packet folder."""

from __future__ import annotations

from pathlib import Path

import torch

from tests.loopback import serve

from .conftest import fit_args


def _fit(packets: str, store: Path, root: Path) -> dict[str, torch.Tensor]:
    from semoco_generator.train.lightning_cli import run_lightning

    args = fit_args(Path("PACKETS"), store, root, 3)
    args[args.index("PACKETS")] = packets
    cli = run_lightning("fit", args)
    return {k: v.detach().clone() for k, v in cli.model.state_dict().items()}


def test_fit_from_http_equals_the_local_folder(packets: Path, text_store: Path, tmp_path: Path):
    local = _fit(str(packets), text_store, tmp_path / "local")
    with serve(packets) as url:
        remote = _fit(url, text_store, tmp_path / "http")
    assert remote.keys() == local.keys()
    assert all(torch.equal(remote[k], local[k]) for k in local)
