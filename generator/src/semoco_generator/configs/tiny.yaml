# A dual-axis generator that trains on two CPU cores in minutes (the demo, tests).
# Same structure, objective and recipe as lite.yaml (both axes, GQA, RoPE, QK-norm,
# SwiGLU, null-text token at 0.1, the paper's loss weights, AdamW (0.9, 0.95) wd 0.01,
# warm-up + cosine, clip 1.0, seed 3407); smaller widths (temporal 128 x 4 layers,
# code predictor 64 x 2 layers), batch 16, float32 on the CPU, and the step counts
# scaled to the run: of the paper's 100,000 steps, 4 % warm up (4,000) and 5 % ramp
# lambda_code (5,000), so 600 steps warm up for 24 and ramp for 30. The learning rate
# is 2e-3 instead of 2e-4: a model this small, trained this briefly, needs the larger
# step (a deviation for the demo only). Steps and rate were chosen on the validation
# split's text-to-motion R@3 (docs/experiments.md).
#   semoco-generator fit --config tiny --data.packet_dir runs/demo/packets \
#       --data.text_store runs/demo/textfeats
seed_everything: 3407
# torch intra-op threads: two on two idle cores; where something else holds a core use --threads 1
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
  # per_clip: one example per clip, its caption drawn per epoch (the demo's behaviour so far);
  # pairs (the paper's, lite.yaml / base.yaml): one example per (clip, caption) each epoch
  caption_sampling: per_clip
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
