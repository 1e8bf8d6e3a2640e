"""Retrieval model: the loss terms, the teacher and evaluator roles, and the evaluation protocol."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from semoco_motion.errors import MotionInputError
from semoco_motion.retrieval import RetrievalConfig, RetrievalModel, load_evaluator, load_teacher
from semoco_motion.retrieval.evaluate import pair_retrieval
from semoco_motion.retrieval.fit import load_config
from semoco_motion.retrieval.losses import (
    LossConfig,
    gaussian_kl,
    info_nce,
    near_duplicates,
    normalize_caption,
    tmr_loss,
)
from semoco_motion.retrieval.model import length_groups, sinusoidal_positions
from tests.motion.test_retrieval_data import synth_joints

TINY = {
    "latent_dim": 32,
    "num_layers": 1,
    "decoder_layers": 1,
    "num_heads": 2,
    "ff_dim": 64,
    "text_width": 16,
    "text_encoder_id": "hash:16@tokens-v1",
}


def _model(seed: int = 0) -> RetrievalModel:
    torch.manual_seed(seed)
    model = RetrievalModel(RetrievalConfig(**TINY))
    model.set_feature_stats(torch.zeros(186), torch.ones(186) * 0.5, 10)
    return model


@pytest.fixture(scope="module")
def windows() -> torch.Tensor:
    g = torch.Generator().manual_seed(3)
    clips = [torch.from_numpy(synth_joints(a, 80, g)) for a in ("walk_forward", "jump", "wave_left")]
    return torch.stack([c[:64] for c in clips])


def test_paper_defaults() -> None:
    cfg = RetrievalConfig()
    assert (cfg.latent_dim, cfg.num_layers, cfg.decoder_layers, cfg.num_heads, cfg.ff_dim, cfg.dropout) == (
        256,
        6,
        6,
        4,
        1024,
        0.1,
    )
    model = RetrievalModel(cfg)
    assert math.isclose(1 / model.logit_scale.exp().item(), 0.1, rel_tol=1e-6)
    layer = model.motion_encoder.layers.layers[0]
    assert layer.activation is F.gelu and layer.self_attn.num_heads == 4
    loss = LossConfig()
    assert (loss.recon, loss.contrastive, loss.latent, loss.kl, loss.cross_kl) == (1.0, 0.1, 1e-5, 1e-5, 1e-5)
    paper = load_config("paper")
    assert paper["data"]["batch_size"] == 256 and paper["optim"]["lr"] == 1e-4 and paper["seed"] == 3407
    assert {k: paper["model"][k] for k in ("latent_dim", "num_layers", "num_heads", "ff_dim")} == {
        "latent_dim": 256,
        "num_layers": 6,
        "num_heads": 4,
        "ff_dim": 1024,
    }


def test_paper_scale_teacher_descriptor(windows: torch.Tensor) -> None:
    model = RetrievalModel(RetrievalConfig()).freeze()
    assert model.window_descriptor(windows).shape == (3, 256)


def test_loss_terms() -> None:
    torch.manual_seed(0)  # random negatives could otherwise land close enough to matter at scale 100
    mu = torch.randn(4, 8)
    lv = torch.randn(4, 8) * 0.1
    assert gaussian_kl(mu, lv, mu, lv).abs() < 1e-6
    ref = torch.distributions.kl_divergence(
        torch.distributions.Normal(mu, (0.5 * lv).exp()), torch.distributions.Normal(0.0, 1.0)
    ).mean()
    assert torch.allclose(gaussian_kl(mu, lv, torch.zeros_like(mu), torch.zeros_like(lv)), ref, atol=1e-6)
    # Perfectly aligned pairs at a small temperature: InfoNCE near zero; masking a duplicate pair
    # whose latents coincide removes the only confusable negative.
    z = F.normalize(torch.randn(4, 8), dim=-1)
    z[1] = z[0]
    scale = torch.tensor(math.log(100.0))
    same = near_duplicates(torch.randn(4, 3), ["a", "a", "b", "c"], 0.99)
    assert same[0, 1] and same[1, 0] and not same[0, 2]
    assert info_nce(z, z, scale, same) < 1e-3 < info_nce(z, z, scale)
    assert normalize_caption("A man, walks!  ") == "a man walks"


def test_tmr_loss_combines_weighted_terms() -> None:
    model = _model()
    motion = torch.randn(3, 10, 186)
    mask = torch.ones(3, 10, dtype=torch.bool)
    mask[2, 6:] = False
    text = torch.randn(3, 5, 16)
    tmask = torch.ones(3, 5, dtype=torch.bool)
    model.eval()
    out = tmr_loss(
        LossConfig(),
        model.decode,
        motion,
        mask,
        model.encode_text(text, tmask),
        model.encode_motion(motion, mask),
        model.logit_scale,
        sample=False,
    )
    expected = sum(getattr(LossConfig(), k) * v for k, v in out.terms.items())
    assert torch.allclose(out.total, expected) and set(out.terms) == {
        "recon",
        "contrastive",
        "latent",
        "kl",
        "cross_kl",
    }
    out.total.backward()
    assert model.logit_scale.grad is not None and model.text_encoder.proj.weight.grad is not None


def test_teacher_descriptors_unit_deterministic_frozen(windows: torch.Tensor) -> None:
    model = _model()
    model.train()  # the descriptor must not depend on the mode the caller left the model in
    d1 = model.window_descriptor(windows)
    d2 = model.window_descriptor(windows)
    assert d1.shape == (3, 32) and torch.equal(d1, d2)
    assert torch.allclose(d1.norm(dim=-1), torch.ones(3), atol=1e-5)
    assert not d1.requires_grad and model.training
    single = model.window_descriptor(windows[1:2])
    assert torch.allclose(single[0], d1[1], atol=1e-5)
    with pytest.raises(MotionInputError):
        model.window_descriptor(windows[0])


def test_embed_motion_list_equals_padded(windows: torch.Tensor) -> None:
    model = _model()
    clips = [windows[0, :50], windows[1], windows[2, :30]]
    from_list = model.embed_motion(clips, fps=50.0)
    padded = torch.zeros(3, 64, 77, 3)
    for i, c in enumerate(clips):
        padded[i, : len(c)] = c
    from_batch = model.embed_motion(padded, lengths=[50, 64, 30], fps=50.0)
    assert from_list.shape == (3, 32)
    assert torch.allclose(from_list, from_batch, atol=1e-5)
    text = model.embed_text(
        torch.randn(2, 4, 16), torch.tensor([[1, 1, 0, 0], [1, 1, 1, 1]], dtype=torch.bool)
    )
    assert torch.allclose(text.norm(dim=-1), torch.ones(2), atol=1e-5)


def test_length_groups_compute_what_the_whole_padded_batch_computes() -> None:
    model = _model().eval()
    lengths = [40, 7, 64, 23, 64, 1, 50, 12, 33]
    g = torch.Generator().manual_seed(5)
    mask = torch.arange(64)[None] < torch.tensor(lengths)[:, None]
    x = torch.randn(len(lengths), 64, 186, generator=g) * mask[..., None]
    groups = length_groups(mask, 4)
    assert sorted(torch.cat([rows for rows, _ in groups]).tolist()) == list(range(len(lengths)))
    for rows, frames in groups:  # each run is cut to its own longest row, and runs grow in length
        assert frames == max(lengths[i] for i in rows.tolist())
    assert [f for _, f in groups] == sorted(f for _, f in groups) and groups[0][1] < 64
    full = length_groups(torch.ones(9, 64, dtype=torch.bool), 4)  # nothing to cut: one run
    assert len(full) == 1 and full[0][0].tolist() == list(range(9)) and full[0][1] == 64
    with torch.no_grad():
        mu, logvar = model.encode_motion(x, mask)
        whole = model.motion_encoder(x, mask)
        assert torch.allclose(mu, whole[0], atol=1e-5) and torch.allclose(logvar, whole[1], atol=1e-5)
        z = torch.randn(len(lengths), 32, generator=g)
        decoded = model.decode(z, mask)
        assert decoded.shape == x.shape and torch.allclose(decoded, model.motion_decoder(z, mask), atol=1e-5)
        assert not decoded[~mask].any()
    # gradients reach every row through the regrouping
    model.train()
    x.requires_grad_(True)
    # (a random readout: the sum of a layer norm's outputs has no gradient)
    (model.encode_motion(x, mask)[0] * torch.randn(len(lengths), 32, generator=g)).sum().backward()
    assert all(x.grad[i, :n].abs().sum() > 0 for i, n in enumerate(lengths))


@pytest.mark.parametrize("attention_dropout", [0.0, 0.1])
def test_decoder_one_token_memory_is_the_transformer_decoder(attention_dropout: float) -> None:
    """The decoder's read-off cross-attention gives nn.TransformerDecoder's outputs, gradients and dropout."""
    torch.manual_seed(3)
    model = RetrievalModel(
        RetrievalConfig(**{**TINY, "dropout": 0.2, "attention_dropout": attention_dropout})
    )
    decoder = model.motion_decoder
    g = torch.Generator().manual_seed(4)
    mask = torch.arange(48)[None] < torch.tensor([48, 30, 5, 41])[:, None]
    z = torch.randn(4, 32, generator=g)
    queries = sinusoidal_positions(48, 32).expand(4, -1, -1)

    def general() -> torch.Tensor:  # the layers' own forward: queries attend to the one memory token
        return decoder.out(decoder.layers(queries, z[:, None], tgt_key_padding_mask=~mask)) * mask[..., None]

    decoder.eval()
    with torch.no_grad():
        assert torch.allclose(decoder(z, mask), general(), atol=1e-5)
    decoder.train()
    outputs, grads = [], []
    for forward in (lambda: decoder(z, mask), general):
        torch.manual_seed(11)  # the same dropout draws in training
        decoder.zero_grad()
        out = forward()
        (out * torch.randn(out.shape, generator=torch.Generator().manual_seed(1))).sum().backward()
        outputs.append(out.detach())
        grads.append(torch.cat([p.grad.flatten() for p in decoder.parameters()]))
    assert torch.allclose(outputs[0], outputs[1], atol=1e-5)
    assert torch.allclose(grads[0], grads[1], atol=1e-4)
    assert not torch.equal(outputs[0], decoder.eval()(z, mask))  # dropout was live in training


def test_save_load_identical_and_roles(tmp_path: Path, windows: torch.Tensor) -> None:
    model = _model()
    model_id = model.save_pretrained(tmp_path / "teacher", extra={"training": {"seed": 1}})
    loaded = load_teacher(tmp_path / "teacher")
    assert loaded.model_id == model_id and model_id.startswith("tmr-")
    assert not any(p.requires_grad for p in loaded.parameters())
    assert torch.equal(loaded.window_descriptor(windows), model.window_descriptor(windows))
    assert torch.equal(loaded.feature_std, model.feature_std)
    with pytest.raises(MotionInputError, match="is the teacher"):
        load_evaluator(tmp_path / "teacher", teacher=tmp_path / "teacher")
    _model(seed=5).save_pretrained(tmp_path / "same_seed", extra={"training": {"seed": 1}})
    with pytest.raises(MotionInputError, match="same seed"):
        load_evaluator(tmp_path / "same_seed", teacher=tmp_path / "teacher")
    _model(seed=5).save_pretrained(tmp_path / "evaluator", extra={"training": {"seed": 2}})
    assert load_evaluator(tmp_path / "evaluator", teacher=tmp_path / "teacher").model_id != model_id


def test_pair_retrieval_planted_case() -> None:
    n = 40
    motion = torch.eye(n)
    text = torch.eye(n)
    # Texts 20..39 point at the next clip's motion: their own clip ranks second.
    text[20:] = F.normalize(0.9 * torch.roll(torch.eye(n), -1, dims=1)[20:] + 0.1 * torch.eye(n)[20:], dim=-1)
    res = pair_retrieval(text, motion, torch.arange(n), gallery_size=32, repeats=5)
    full = res["full"]
    assert full["t2m"]["R@1"] == 0.5 and full["t2m"]["R@2"] == 1.0 and full["t2m"]["MedR"] == 1.5
    assert full["chance"]["R@1"] == 1 / n and full["chance"]["MedR"] == (n + 1) / 2
    gal = res["gallery"]
    assert gal["size"] == 32 and gal["chance"]["R@1"] == 1 / 32
    assert 0.5 <= gal["t2m"]["R@1"]["mean"] <= 1.0 and gal["t2m"]["R@2"]["mean"] == 1.0
    # Two captions of one clip share its motion row and never cost each other rank.
    res = pair_retrieval(
        torch.eye(4)[[0, 0, 1, 2, 3]], torch.eye(4), torch.tensor([0, 0, 1, 2, 3]), gallery_size=32
    )
    assert res["gallery"] is None and res["full"]["t2m"]["R@1"] == 1.0 and res["full"]["m2t"]["R@1"] == 1.0
    assert res["gallery_draw"] is None


def test_pair_retrieval_galleries_of_distinct_labels() -> None:
    # 40 labels of 4 takes each; a take's caption is its label's (the same text for all 4 takes)
    labels = [f"content{i % 10}/style{i // 10}" for i in range(40) for _ in range(4)]
    centres = F.normalize(torch.randn(40, 8, generator=torch.Generator().manual_seed(3)), dim=-1)
    label_of = torch.arange(40).repeat_interleave(4)
    motion = centres[label_of] + 0.05 * torch.randn(160, 8, generator=torch.Generator().manual_seed(4))
    res = pair_retrieval(centres[label_of], motion, torch.arange(160), gallery_size=32, repeats=5,
                         clip_labels=labels)  # fmt: skip
    draw = res["gallery_draw"]
    # as many galleries of 32 distinct labels as 40 labels x 4 takes fill (a label at most once in
    # each): 5 galleries, 160 clips, every label in 4 of them
    shape = (draw["gallery_size"], draw["galleries"], draw["clips_per_repeat"], draw["repeats"])
    assert shape == (32, 5, 160, 5)
    assert draw["chance"] == 1 / 32 and res["num_labels"] == 40
    # a take of the query's own label is never a wrong candidate: every caption finds its label
    assert res["gallery"]["t2m"]["R@1"]["mean"] == 1.0
    assert res["full"]["t2m"]["R@1"] == 1.0 and res["full"]["size"] == 40
    # without labels the same captions lose to their label's other takes
    plain = pair_retrieval(centres[label_of], motion, torch.arange(160), gallery_size=32, repeats=5)
    assert plain["gallery"]["t2m"]["R@1"]["mean"] < 0.9


def test_attention_dropout_reaches_every_attention_and_defaults_to_dropout() -> None:
    def attention_rates(model: RetrievalModel) -> set[float]:
        return {m.dropout for m in model.modules() if isinstance(m, torch.nn.MultiheadAttention)}

    assert attention_rates(RetrievalModel(RetrievalConfig(**TINY))) == {0.1}  # TMR's layers: one rate
    model = RetrievalModel(RetrievalConfig(**TINY, attention_dropout=0.0))
    assert attention_rates(model) == {0.0}
    # the other dropouts keep theirs
    assert {m.p for m in model.modules() if isinstance(m, torch.nn.Dropout)} == {0.1}
    # encoder self-attention, decoder self- and cross-attention: all of them
    assert sum(isinstance(m, torch.nn.MultiheadAttention) for m in model.modules()) >= 4


def test_tiny_evaluator_config_judges_whole_clips_with_another_seed() -> None:
    teacher, evaluator = load_config("tiny"), load_config("tiny_evaluator")
    # the evaluator embeds the first max_seconds of a clip: whole demo clips, not the teacher's 2 s windows
    assert evaluator["data"]["max_seconds"] >= 10.0 > teacher["data"]["max_seconds"]
    assert evaluator["seed"] != teacher["seed"]  # load_evaluator refuses a model with the teacher's seed
    # one architecture in two roles; only its training dropout differs
    assert {**evaluator["model"], "dropout": None} == {**teacher["model"], "dropout": None}


def test_evaluate_reports_each_source_alone(monkeypatch):
    """A split of two sources: the report's per_source blocks score each source's clips alone."""
    from types import SimpleNamespace

    from semoco_motion.retrieval import evaluate as ev
    from semoco_motion.retrieval.data import Clip

    # 40 synthetic clips (each its own label) and 40 labelled takes of 10 labels
    clips = [Clip(f"s{i}", torch.zeros(4, 30, 3), [f"syn {i}"], "", "synthetic") for i in range(40)]
    clips += [
        Clip(f"b{i}", torch.zeros(4, 30, 3), [f"take {i % 10}"], f"l{i % 10}", "bandai") for i in range(40)
    ]
    index = {c.key: i for i, c in enumerate(clips)}
    caption_clip = {c.captions[0]: index[c.key] for c in clips}
    generator = torch.Generator().manual_seed(0)
    motion_emb = torch.nn.functional.normalize(torch.randn(len(clips), 16, generator=generator), dim=-1)
    # a take's text matches every take of its label equally: labels, not clips, are what text can tell
    for i in range(40, 80):
        motion_emb[i] = motion_emb[40 + (i - 40) % 10]

    class Model:
        model_id = "tmr-test"
        config = SimpleNamespace(text_encoder_id="enc", max_frames=60)

        def __init__(self):
            self.pending = []

        def embed_features(self, feats):
            rows = self.pending[: len(feats)]
            del self.pending[: len(feats)]
            return motion_emb[rows]

        def embed_text(self, keys, _mask):
            return torch.stack([motion_emb[caption_clip[k]] for k in keys])

    model = Model()
    model.pending = list(range(len(clips)))

    class Store:
        def __init__(self, *args, **kwargs):
            pass

        def batch(self, captions):
            return list(captions), None

    monkeypatch.setattr(ev, "load_clips", lambda corpus, split: clips)
    monkeypatch.setattr(ev, "TextFeatureStore", Store)
    monkeypatch.setattr(ev, "motion_features", lambda j: j)
    report = ev.evaluate_retrieval(model, "corpus", "test", "store", gallery_size=8, repeats=5)
    assert set(report["per_source"]) == {"synthetic", "bandai"}
    bandai = report["per_source"]["bandai"]
    assert bandai["num_clips"] == 40 and bandai["num_captions"] == 40
    # galleries of distinct labels: a take's own label is always found first
    assert bandai["gallery"]["t2m"]["R@1"]["mean"] == 1.0
    assert report["per_source"]["synthetic"]["gallery"]["t2m"]["R@1"]["mean"] == 1.0
