"""``sample_packets(on_packet=...)`` hands out every packet as it is sampled and changes nothing sampled."""

from __future__ import annotations

import pytest
import torch

from semoco_generator.infer.sampling import SamplingConfig, sample_packets
from semoco_generator.models import DualAxisLM, GeneratorConfig


@pytest.mark.parametrize("forced", [False, True])
def test_callback_sees_every_kept_packet_in_order(forced: bool) -> None:
    torch.manual_seed(0)
    model = DualAxisLM(GeneratorConfig.tiny(codebook_sizes=(8,) * 16, text_dim=12)).eval()
    g = torch.Generator().manual_seed(1)
    text, mask = torch.randn(3, 5, 12, generator=g), torch.ones(3, 5, dtype=torch.bool)
    # an EOS head that fires for row 1 only from its fourth call on (packet 5): the rows end at different lengths
    calls = {"n": 0}

    def eos(_m, _i, out):
        calls["n"] += 1
        out = torch.full_like(out, -10.0)
        if calls["n"] >= 4:
            out[1] = 10.0
        return out

    model.eos_head.register_forward_hook(eos)
    settings = SamplingConfig(max_packets=9, min_packets=2)
    lengths = [5, 7, 9] if forced else None
    plain = sample_packets(
        model, text, mask, settings, lengths=lengths, generator=torch.Generator().manual_seed(3)
    )
    seen: list[list[torch.Tensor]] = [[], [], []]
    steps: list[int] = []

    def on_packet(t: int, packets: torch.Tensor, kept: torch.Tensor) -> None:
        steps.append(t)
        for i in range(3):
            if kept[i]:
                seen[i].append(packets[i])

    calls["n"] = 0
    streamed = sample_packets(model, text, mask, settings, lengths=lengths,
                              generator=torch.Generator().manual_seed(3), on_packet=on_packet)  # fmt: skip
    assert steps == list(range(len(steps)))
    for a, b, got in zip(plain, streamed, seen, strict=True):
        assert torch.equal(a, b)
        assert torch.equal(torch.stack(got), b)
    assert [x.shape[0] for x in streamed] == ([5, 7, 9] if forced else [9, 5, 9])


def test_an_exception_in_the_callback_ends_sampling() -> None:
    torch.manual_seed(0)
    model = DualAxisLM(GeneratorConfig.tiny(codebook_sizes=(8,) * 16, text_dim=12)).eval()
    text, mask = torch.randn(1, 3, 12), torch.ones(1, 3, dtype=torch.bool)

    class Stop(Exception):
        pass

    def cancel(t: int, _p, _k) -> None:
        if t == 2:
            raise Stop

    with pytest.raises(Stop):
        sample_packets(model, text, mask, SamplingConfig(), lengths=[20], on_packet=cancel)
