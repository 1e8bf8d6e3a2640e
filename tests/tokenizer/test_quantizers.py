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


def quantizer_jacobian(q, x: torch.Tensor) -> torch.Tensor:
    """d(decoder input)/d(latent) as an ``[n, n]`` matrix, n = x.numel()."""
    jac = torch.autograd.functional.jacobian(lambda z: q(z).quantized, x)
    return jac.reshape(x.numel(), x.numel())


def q_levels(q: SplitQuantizer | SingleChainQuantizer) -> int:
    return q.kinematic.levels if isinstance(q, SplitQuantizer) else q.chain.levels - 1


@pytest.mark.parametrize("dropout", [0.0, 1.0])
def test_single_chain_gradient_is_exactly_the_identity(dropout):
    torch.manual_seed(0)
    q = warmed_up("single_chain", quantizer_dropout=dropout)
    x = torch.randn(3, 2, 8)
    out = q(x)
    if dropout:
        assert (out.active_levels < q_levels(q)).all()  # every sample really truncated
    assert not torch.allclose(out.quantized, x)  # the value is the quantized sum ...
    assert torch.equal(quantizer_jacobian(q, x), torch.eye(x.numel()))  # ... the gradient the identity


@pytest.mark.parametrize("dropout", [0.0, 1.0])
def test_split_gradient_is_the_identity_in_code_space(dropout):
    torch.manual_seed(0)
    q = warmed_up("split", quantizer_dropout=dropout)
    x = torch.randn(3, 2, 8)
    # at initialisation the projections compose to I, so the whole quantizer passes I
    assert torch.allclose(quantizer_jacobian(q, x), torch.eye(x.numel()), atol=1e-5)
    # with any projections, the Jacobian is that of the network without quantizers:
    # P_sem_out P_sem_in + P_kin_out P_kin_in per packet (a per-level estimator would
    # weigh P_kin_out P_kin_in by the number of active levels)
    with torch.no_grad():
        for lin in (q.sem_in, q.kin_in, q.sem_out, q.kin_out):
            lin.weight.normal_(0, 0.3)
    w = q.sem_out.weight @ q.sem_in.weight + q.kin_out.weight @ q.kin_in.weight
    expect = torch.block_diag(*[w] * 6)
    assert torch.allclose(quantizer_jacobian(q, x), expect, atol=1e-5)
    # identity projections halved on the way out: exactly I, bit for bit
    with torch.no_grad():
        for lin, scale in ((q.sem_in, 1.0), (q.kin_in, 1.0), (q.sem_out, 0.5), (q.kin_out, 0.5)):
            lin.weight.copy_(scale * torch.eye(8))
    assert torch.equal(quantizer_jacobian(q, x), torch.eye(x.numel()))


@pytest.mark.parametrize("dropout", [0.0, 1.0])
def test_split_latent_straight_through_is_exactly_the_identity(dropout):
    torch.manual_seed(0)
    q = warmed_up("split", quantizer_dropout=dropout, straight_through="latent")
    with torch.no_grad():
        q.kin_out.weight.normal_(0, 0.3)
    x = torch.randn(3, 2, 8)
    assert torch.equal(quantizer_jacobian(q, x), torch.eye(x.numel()))


def test_split_projections_receive_gradients():
    torch.manual_seed(0)
    q = warmed_up("split")
    h = torch.randn(4, 5, 8, requires_grad=True)
    projections = (q.sem_in, q.kin_in, q.sem_out, q.kin_out)
    # code-space straight-through: the decoder's gradient reaches all four projections ...
    q(h).quantized.pow(2).sum().backward()
    assert all(p.weight.grad.abs().sum() > 0 for p in projections)
    # ... the commitment loss the input projections ...
    q.zero_grad()
    q(h).commitment.backward()
    assert q.sem_in.weight.grad.abs().sum() > 0 and q.kin_in.weight.grad.abs().sum() > 0
    # ... and the semantic embeddings carry the head's gradient to P_sem_in, P_sem_out and the latent
    q.zero_grad()
    h.grad = None
    q(h).semantic.sum().backward()
    assert q.sem_in.weight.grad.abs().sum() > 0 and q.sem_out.weight.grad.abs().sum() > 0
    assert h.grad.abs().sum() > 0


def test_latent_straight_through_trains_projections_through_the_vq_loss():
    torch.manual_seed(0)
    q = warmed_up("split", straight_through="latent")
    h = torch.randn(4, 5, 8, requires_grad=True)
    q(h).quantized.pow(2).sum().backward()
    assert all(p.weight.grad is None for p in (q.sem_in, q.kin_in, q.sem_out, q.kin_out))
    out = q(h)
    assert "commitment/align" in out.metrics
    out.commitment.backward()
    assert all(p.weight.grad.abs().sum() > 0 for p in (q.sem_in, q.kin_in, q.sem_out, q.kin_out))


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


def _nearest(x: torch.Tensor, e: torch.Tensor) -> torch.Tensor:
    """Exact nearest neighbours in float64 (the reference the fast search must equal)."""
    return torch.cdist(x.double(), e.double()).argmin(-1)


def test_search_is_the_exact_nearest_neighbour():
    torch.manual_seed(0)
    cb = EMACodebook(256, 32)
    with torch.no_grad():
        cb.embedding.copy_(torch.randn(256, 32) * torch.rand(256, 1) * 3)  # codes of different norms
    x = torch.randn(4096, 32) * 2
    assert torch.equal(cb.quantize(x), _nearest(x, cb.embedding))
    assert cb.quantize(x.reshape(2, 2048, 32)).shape == (2, 2048)
    # ties go to the first code, as argmin would
    with torch.no_grad():
        cb.embedding[7] = cb.embedding[3]
    assert not (cb.quantize(cb.embedding[[3, 7]]) == 7).any()


def test_cached_norms_follow_every_codebook_change():
    torch.manual_seed(0)
    cb = EMACodebook(16, 4, dead_code_threshold=1.0).train()
    x = torch.randn(256, 4)

    def check() -> None:
        assert torch.equal(cb.quantize(x), _nearest(x, cb.embedding))
        assert torch.allclose(cb.half_norms(), 0.5 * cb.embedding.pow(2).sum(-1))

    cb(torch.randn(64, 4))  # initialisation and one EMA step
    check()
    for _ in range(3):  # EMA steps with dead-code replacement (data far from half of the codes)
        _, _, m = cb(torch.randn(64, 4) + 4.0 * (torch.rand(64, 1) > 0.5))
        check()
    assert m["dead_codes"] >= 0
    with torch.no_grad():  # a direct write into the buffer
        cb.embedding[0] = 10.0
    check()
    other = EMACodebook(16, 4).train()
    other(torch.randn(64, 4) * 5)
    cb.load_state_dict(other.state_dict())
    check()
    assert torch.equal(cb.quantize(x), other.quantize(x))
    cb.to(torch.float64).to(torch.float32)  # a new buffer
    check()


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
