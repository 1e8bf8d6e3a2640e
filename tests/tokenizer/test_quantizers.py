"""EMA codebooks, residual VQ, and the split / single-chain packet quantizers (tiny sizes, CPU)."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp

from semoco_tokenizer.models import (
    CodecConfig,
    EMACodebook,
    SingleChainQuantizer,
    SplitQuantizer,
    build_quantizer,
)

KINDS = ("split", "single_chain")


def small_config(kind: str = "split", **overrides) -> CodecConfig:
    base = dict(quantizer=kind, latent_dim=8, code_dim=8, codebook_size=16, kinematic_levels=4)
    base.update(overrides)
    return CodecConfig.tiny(**base)


def warmed_up(kind: str, steps: int = 3, **overrides) -> SplitQuantizer | SingleChainQuantizer:
    """A quantizer whose codebooks have been initialised and updated from data."""
    q = build_quantizer(small_config(kind, **overrides)).train()
    for _ in range(steps):
        q(torch.randn(8, 6, 8))
    return q


# --- straight-through --------------------------------------------------------------


@pytest.mark.parametrize("dropout", [0.0, 1.0])
@pytest.mark.parametrize("kind", KINDS)
def test_straight_through_is_exactly_the_identity(kind, dropout):
    torch.manual_seed(0)
    q = warmed_up(kind, quantizer_dropout=dropout)
    x = torch.randn(3, 2, 8)
    out = q(x)
    if dropout:
        assert (out.active_levels < q_levels(q)).all()  # every sample really truncated
    jac = torch.autograd.functional.jacobian(lambda z: q(z).quantized, x)
    n = x.numel()
    assert torch.equal(jac.reshape(n, n), torch.eye(n))
    # and the value is the quantized sum, not the latent
    assert not torch.allclose(out.quantized, x)


def q_levels(q: SplitQuantizer | SingleChainQuantizer) -> int:
    return q.kinematic.levels if isinstance(q, SplitQuantizer) else q.chain.levels - 1


def test_split_projections_receive_gradients():
    torch.manual_seed(0)
    q = warmed_up("split")
    h = torch.randn(4, 5, 8, requires_grad=True)
    out = q(h)
    # the decoder's gradient reaches the output projections (through the code vectors) ...
    out.quantized.pow(2).sum().backward()
    assert q.sem_out.weight.grad.abs().sum() > 0 and q.kin_out.weight.grad.abs().sum() > 0
    assert q.sem_in.weight.grad is None and q.kin_in.weight.grad is None
    # ... the commitment loss reaches the input projections and the latent ...
    q.zero_grad()
    q(h).commitment.backward()
    assert q.sem_in.weight.grad.abs().sum() > 0 and q.kin_in.weight.grad.abs().sum() > 0
    # ... and the semantic embeddings carry the head's gradient back to P_sem_in and the latent
    q.zero_grad()
    h.grad = None
    q(h).semantic.sum().backward()
    assert q.sem_in.weight.grad.abs().sum() > 0 and h.grad.abs().sum() > 0


# --- EMA codebook -------------------------------------------------------------------


def test_codebook_initialises_from_the_first_training_batch_only():
    torch.manual_seed(0)
    cb = EMACodebook(8, 4)
    x = torch.randn(32, 4)
    cb.eval()(x)
    assert not bool(cb.initialised) and cb.embedding.abs().sum() == 0  # eval never trains
    cb.train()(x)
    assert bool(cb.initialised)
    # every code started at count 1, then one EMA step with the batch's 32 assignments
    assert torch.allclose(cb.cluster_size.sum(), torch.tensor(0.99 * 8 + 0.01 * 32))
    before = cb.embedding.clone()
    cb(torch.randn(32, 4) + 5.0)
    assert not torch.equal(before, cb.embedding)  # moved by EMA / replacement, not re-initialised


def test_ema_step_is_the_decayed_mean():
    cb = EMACodebook(1, 3, decay=0.9, dead_code_threshold=0.0).train()
    a = torch.tensor([[1.0, 2.0, 3.0]])
    cb(a)  # initialise: code = a, count 1
    x = torch.tensor([[3.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    cb(x)
    count = 0.9 * 1.0 + 0.1 * 2
    expect = (0.9 * a + 0.1 * x.sum(0)) / count
    assert torch.allclose(cb.cluster_size, torch.tensor([count]))
    assert torch.allclose(cb.embedding, expect, atol=1e-5)


def test_masked_vectors_do_not_update_the_codebook():
    torch.manual_seed(0)
    cb = EMACodebook(4, 2).train()
    cb(torch.randn(16, 2))
    state = {k: v.clone() for k, v in cb.state_dict().items()}
    cb(torch.randn(16, 2), valid=torch.zeros(16, dtype=torch.bool))
    assert all(torch.equal(state[k], v) for k, v in cb.state_dict().items())


def test_dead_codes_are_replaced_and_their_count_reset():
    torch.manual_seed(0)
    cb = EMACodebook(8, 4, decay=0.99, dead_code_threshold=1.0).train()
    cb(torch.randn(64, 4))
    with torch.no_grad():  # code 3 far from all data: it wins nothing and its count is low
        cb.embedding[3] = 1e3
        cb.embed_sum[3] = 1e3 * 0.5
        cb.cluster_size[3] = 0.5
    x = torch.randn(64, 4)
    codes, _, metrics = cb(x)
    assert not (codes == 3).any()
    assert metrics["dead_codes"] >= 1
    assert (cb.embedding[3] == x).all(-1).any()  # it is now one of the batch's vectors
    assert cb.cluster_size[3] == cb.fresh_count == 1.0
    assert torch.allclose(cb.embed_sum[3], cb.embedding[3] * cb.fresh_count)


@pytest.mark.parametrize("kind", KINDS)
def test_state_dict_holds_ema_state_and_reloads_exactly(kind):
    torch.manual_seed(0)
    q = warmed_up(kind)
    sd = q.state_dict()
    prefix = "semantic." if kind == "split" else "chain.codebooks.0."
    for name in ("embedding", "cluster_size", "embed_sum", "initialised"):
        assert prefix + name in sd
    assert sum(k.endswith(".embedding") for k in sd) == 1 + 4
    fresh = build_quantizer(small_config(kind))
    fresh.load_state_dict(sd)
    for k, v in q.state_dict().items():
        assert torch.equal(fresh.state_dict()[k], v), k
    x = torch.randn(2, 7, 8)
    assert torch.equal(fresh.eval().encode(x), q.eval().encode(x))
    # resuming: the loaded flag stops a re-initialisation, so one more step matches too
    q.train(), fresh.train()
    torch.manual_seed(1)
    q(x)
    torch.manual_seed(1)
    fresh(x)
    for k, v in q.state_dict().items():
        assert torch.equal(fresh.state_dict()[k], v), k


# --- quantizer dropout ----------------------------------------------------------------


@pytest.mark.parametrize("kind", KINDS)
def test_dropout_keeps_the_semantic_code_and_one_kinematic_level(kind):
    torch.manual_seed(0)
    q = warmed_up(kind, quantizer_dropout=1.0)
    levels = q_levels(q)
    before = copy.deepcopy(q)  # forward returns codes of the codebooks as they were before its update
    out = q(torch.randn(64, 3, 8))
    k = out.active_levels
    assert ((k >= 1) & (k < levels)).all()
    assert len(k.unique()) == levels - 1  # every truncation 1 .. levels-1 occurs
    # each sample's decoder input is exactly "semantic code + its first k kinematic levels"
    for b in range(8):
        prefix = out.codes[b : b + 1, :, : 1 + int(k[b])]
        assert torch.allclose(out.quantized[b], before.decode(prefix)[0], atol=1e-6)


def test_dropout_rate_and_eval_mode():
    torch.manual_seed(0)
    q = warmed_up("split", quantizer_dropout=0.2)
    out = q(torch.randn(4000, 1, 8))
    rate = (out.active_levels < 4).float().mean()
    assert 0.17 < rate < 0.23
    assert (q.eval()(torch.randn(50, 1, 8)).active_levels == 4).all()


# --- data-parallel ranks ---------------------------------------------------------------


def _ddp_worker(rank: int, rendezvous: str, out_dir: str) -> None:
    dist.init_process_group("gloo", init_method=f"file://{rendezvous}", rank=rank, world_size=2)
    try:
        torch.manual_seed(0)  # same model on both ranks, as DDP would make it
        q = SplitQuantizer(small_config(codebook_size=32)).train()
        torch.manual_seed(100 + rank)  # different data and different random draws per rank
        replaced = 0.0
        for _ in range(4):
            out = q(torch.randn(2, 8, 8) * (1 + rank) + 3 * rank)
            replaced += sum(float(v) for k, v in out.metrics.items() if k.startswith("dead_codes"))
        torch.save({"state": q.state_dict(), "replaced": replaced}, Path(out_dir) / f"rank{rank}.pt")
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_two_ranks_keep_identical_codebooks(tmp_path):
    mp.spawn(_ddp_worker, args=(str(tmp_path / "rendezvous"), str(tmp_path)), nprocs=2)
    a, b = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    assert a["replaced"] > 0  # the broadcast of dead-code replacements was exercised
    for k, v in a["state"].items():
        if "weight" not in k:
            assert torch.equal(v, b["state"][k]), k
    assert bool(a["state"]["semantic.initialised"])
