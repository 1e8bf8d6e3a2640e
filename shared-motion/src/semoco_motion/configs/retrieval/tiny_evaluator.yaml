# The demo's EVALUATOR: tiny.yaml's model trained on whole clips (crops of up to 10 s, paper.yaml's,
# instead of the teacher's 2 s) without dropout for 200 steps, about 2.5 minutes on one CPU core.
# The evaluator embeds the first max_seconds of a clip; at 2 s it saw only a clip's opening
# (synthetic clips start in a relaxed stance; "walks forward, then waves" waves after 2 s).
# Chosen on the validation split (seed 1234, text -> motion R@1 in galleries of 32): 2 s crops, 300
# steps: 0.247 (the earlier demo's evaluator); 10 s crops, 160 steps at lr 2e-3: 0.302; 10 s crops,
# 300 steps at lr 1e-3: 0.494, validation R-sum 4.63 / 7.38 / 7.73 at steps 100 / 200 / 300; a 200-step
# run: best R-sum 6.29. A step at 10 s crops: 0.97 s on one thread, 0.60 s on two (idle cores);
# since the motion encoder and decoder run each batch in four runs of similar length (the same
# outputs; retrieval.model.length_groups) 0.66 s on one thread instead of 0.91 (the batches are
# padded to about 295 frames for a mean of about 190). Steps: as few as keep the demo's teacher and
# evaluator together within 4 minutes (see the dropout note below).
seed: 1234   # the evaluator's seed: load_evaluator refuses a model with the teacher's
# 0.60 s a step instead of 0.97 on idle cores; on a busy CPU two threads cost a lot. make demo runs it
# with --set threads=1 beside the teacher (one thread each: both in 263 s instead of 76 + 272 one after
# the other, the same test report to the last digit; 209 s with their test reports since the length-
# grouped batches)
# Validated every 50 steps, so that the last step is validated too: every 100 left steps 201-250 out of
# every choice (the previous demo's best checkpoint was step 200's, validation R-sum 8.147). In the demo
# since (validation no longer shifting the training's random draws) step 250 has R-sum 8.675, step 200
# 8.453. Before that change, one thread: checked every 50, 7.887 / 8.259 at steps 200 / 250; 200 steps
# (the cosine over 200) 7.122: 250 steps stayed.
# Dropout 0 (tiny.yaml's 0.1 on the residual and feed-forward paths; the teacher keeps it): the tiny
# evaluator underfits in this budget, and the dropout masks' random draws (aten::bernoulli_) were 11%
# of a step (PyTorch profiler, 8 steps). Demo corpus, seed 1234, one thread, validation R-sum: 250 steps
# 9.253 (3.931 / 7.497 / 8.481 / 9.238 at steps 50-200) against dropout 0.1's 8.675 (2.347 / 4.012 /
# 7.006 / 8.453); 200 steps (the cosine over 200) 8.819: used, with the shorter fit.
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
  # PyTorch's CPU attention falls back to the unfused kernel, 6x slower (300 steps 71 -> 62 s here,
  # at the evaluator's 10 s crops 2.3 -> 0.95 s a step); validation R-sum 6.07 -> 5.79 (one seed each)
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
  max_seconds: 10.0     # whole clips (the demo's are 2.5 - 9.9 s)
  num_workers: 0

module:
  val_gallery: 32

checkpoint:
  every_n_steps: 1000

trainer:
  max_steps: 200
  precision: 32-true
  gradient_clip_val: 1.0
  val_check_interval: 50
  check_val_every_n_epoch: null
  log_every_n_steps: 10
  accelerator: cpu
  devices: 1
  strategy: auto
  enable_model_summary: false
