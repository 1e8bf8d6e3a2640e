# A retrieval model that trains in about a minute on one CPU core (the demo corpus):
# the demo's semantic TEACHER. Same objective and data pipeline as paper.yaml; smaller and shorter,
# and trained on 2 s crops, the length of the 64-frame windows it describes for the tokenizer.
# The demo's EVALUATOR, which judges whole clips, is tiny_evaluator.yaml.
seed: 3407
threads: 1   # a tiny model gains nothing from intra-op threads; on a busy CPU they cost a lot

model:
  latent_dim: 64
  num_layers: 2
  decoder_layers: 2
  num_heads: 4
  ff_dim: 128
  dropout: 0.1
  # no dropout on the attention weights (the residual and feed-forward dropouts stay): with it
  # PyTorch's CPU attention falls back to its unfused kernel, several times slower
  attention_dropout: 0.0
  temperature_init: 0.1

loss:
  recon: 1.0
  contrastive: 0.1
  latent: 1.0e-5
  kl: 1.0e-5
  cross_kl: 1.0e-5
  duplicate_cosine: 0.95

optim:
  lr: 1.0e-3
  weight_decay: 0.0
  betas: [0.9, 0.999]
  warmup_steps: 30
  min_lr_ratio: 0.05

data:
  batch_size: 32
  max_seconds: 2.0      # covers a 64-frame (1.28 s) teacher window
  num_workers: 0

module:
  val_gallery: 32

checkpoint:
  every_n_steps: 1000

trainer:
  max_steps: 300
  precision: 32-true
  gradient_clip_val: 1.0
  val_check_interval: 100
  check_val_every_n_epoch: null
  log_every_n_steps: 10
  accelerator: cpu
  devices: 1
  strategy: auto
  enable_model_summary: false
