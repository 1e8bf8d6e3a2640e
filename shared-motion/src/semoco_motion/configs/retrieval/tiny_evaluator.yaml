# The demo's EVALUATOR: tiny.yaml's model trained on whole clips (crops of up to 10 s, paper.yaml's,
# instead of the teacher's 2 s), without dropout, for 400 steps on one CPU core.
# The evaluator embeds the first max_seconds of a clip; at 2 s it would see only a clip's opening
# (synthetic clips start in a relaxed stance; "walks forward, then waves" waves after 2 s).
# Crops, dropout and steps were chosen on the validation split (docs/experiments.md); 600 steps score
# higher still, at twice the demo time beside the teacher (--max-steps 600).
# Validated every 50 steps, so that the last step is validated too. Dropout 0 (tiny.yaml's 0.1 on
# the residual and feed-forward paths; the teacher keeps it): the tiny evaluator underfits in this budget.
seed: 1234   # the evaluator's seed: load_evaluator refuses a model with the teacher's
# two threads on idle cores; make demo passes --set threads=1, since it runs beside another stage
threads: 2

model:
  latent_dim: 64
  num_layers: 2
  decoder_layers: 2
  num_heads: 4
  ff_dim: 128
  # tiny.yaml's is 0.1 (see above)
  dropout: 0.0
  # no dropout on the attention weights (nor, here, on the residual and feed-forward paths): with it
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
  max_seconds: 10.0     # whole clips (the synthesizer's are 2 - 10 s)
  num_workers: 0

module:
  val_gallery: 32

checkpoint:
  every_n_steps: 1000

trainer:
  max_steps: 400
  precision: 32-true
  gradient_clip_val: 1.0
  val_check_interval: 50
  check_val_every_n_epoch: null
  log_every_n_steps: 10
  accelerator: cpu
  devices: 1
  strategy: auto
  enable_model_summary: false
