# A dual-axis generator that trains on two CPU cores in a few minutes (demo, tests).
# Same structure, objective and recipe as lite.yaml (both axes, GQA, RoPE, QK-norm,
# SwiGLU, null-text token at 0.1, the paper's loss weights, AdamW (0.9, 0.95) wd 0.01,
# warm-up + cosine, clip 1.0, seed 3407); smaller widths (temporal 128 x 4 layers,
# code predictor 64 x 2 layers), batch 16, float32 on the CPU, and the step counts
# scaled to the run: of the paper's 100,000 steps, 4 % warm up (4,000) and 5 % ramp
# lambda_code (5,000), so 600 steps warm up for 24 and ramp for 30. The learning rate
# is 2e-3 instead of 2e-4: a model this small, trained this briefly, needs the larger
# step (a deviation for the demo only). Steps and rate chosen on the demo's VALIDATION
# split (37 clips; text-to-motion R@3 in galleries of 32, `evaluate --split val --mode
# once`; real motion 0.567): on the heading-augmented demo codec, lr 1e-3 x 600 steps
# gave 0.254 (FID 0.21), lr 2e-3 x 400 steps 0.282 (FID 0.14); on the earlier codec lr
# 2e-3 x 300 / 400 / 600 gave 0.278 / 0.321 / 0.292 and lr 1e-3 x 600 0.344. Re-checked with
# the whole-clip evaluator (tiny_evaluator.yaml; real motion 0.797 on validation) on the final demo
# codec: lr 2e-3 x 400 0.254, x 800 0.183, lr 1e-3 x 600 0.220. On the codec with pose augmentation
# (real motion 0.797): lr 2e-3 x 400 0.266, x 600 0.373, x 800 0.342 (R@1 0.197, FID 0.035), batch
# 32 x 400 0.189 (these with the 400-step warm-up 16 and ramp 20); so 600 steps at 2e-3, warm-up 24
# and ramp 30 (the paper's shares; with them 0.366 on validation). Training noise dominates these
# single runs: the same config on one thread instead of two (only the float summation order differs)
# gave 0.222; on one thread, weight decay 0.1 gave 0.203 and residual dropout 0.1 (model.generator.dropout,
# not in the paper, off here) 0.370. Speed:
# about 15 GFLOP a step (batch 16 of about
# 76 packets; the depth axis, 16 positions per packet, is two thirds of it); measured
# 0.77 s a step on one thread of the two shared cores under a load of about 5, so an
# unloaded machine runs 600 steps in about 3 minutes on two threads (the demo: see the README).
#   semoco-generator fit --config tiny --data.packet_dir runs/demo/packets \
#       --data.text_store runs/demo/textfeats
seed_everything: 3407
# torch intra-op threads: on the two idle cores a step takes 0.375 s on two threads, 0.575 s on one
# (40 steps each); on a machine where something else holds a core use --threads 1
threads: 2
model:
  preset: tiny
  generator:
    width: 128
    layers: 4
    heads: 4
    kv_heads: 2
    head_dim: 32
    ffn: 256
    depth_width: 64
    depth_layers: 2
    depth_heads: 2
    depth_kv_heads: 1
    depth_ffn: 128
    null_text_prob: 0.1
  loss:
    lambda_code_ramp_steps: 30
  lr: 2.0e-3
  weight_decay: 0.01
  betas: [0.9, 0.95]
  warmup_steps: 24
  min_lr_ratio: 0.05
data:
  packet_dir: runs/demo/packets
  text_store: runs/demo/textfeats
  batch_size: 16
  num_workers: 0
  max_packets: 300
  max_text_tokens: 64
  uncaptioned: null_text
  codec_id: null
  text_encoder_id: null
  shuffle_buffer: 256
  bucket_batches: 8
  seed: 3407
trainer:
  accelerator: cpu
  devices: 1
  strategy: auto
  precision: 32-true
  max_steps: 600
  gradient_clip_val: 1.0
  val_check_interval: 100
  check_val_every_n_epoch: null
  num_sanity_val_steps: 0
  log_every_n_steps: 10
  enable_model_summary: false
  default_root_dir: runs/demo/generator
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/demo/generator
      name: tiny
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val_loss
        mode: min
        save_top_k: 1
        save_last: true
        filename: best-{step:06d}
        auto_insert_metric_name: false
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args:
        logging_interval: step
    # Lightning's bar on a terminal, one log line every 30 s elsewhere (semoco_motion.train.progress)
    - class_path: semoco_motion.train.progress.ProgressLog
      init_args:
        every_s: 30
