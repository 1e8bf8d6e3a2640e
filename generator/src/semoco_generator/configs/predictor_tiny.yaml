# A motion predictor that trains on one CPU core in about eight minutes (demo, tests).
# Same structure, objective and recipe as predictor_lite.yaml (both axes without a text
# path, GQA, RoPE, QK-norm, SwiGLU, the paper's loss weights, AdamW (0.9, 0.95) wd 0.1,
# warm-up + cosine, clip 1.0, seed 3407, context 2,048 packets, no loss on the observed
# prefix); the widths of tiny.yaml, batch 16, float32 on the CPU, and short schedules:
# of the paper's 100,000 steps 1 % warm up (1,000) and 5 % ramp lambda_code (5,000),
# scaled to 600 steps, 6 and 30, kept at the 2,000 steps below (measured with them). The
# learning rate is 2e-3 instead of 2.5e-4: a model this small, trained this briefly, needs
# the larger step (a deviation for the demo only).
# 2,000 steps, chosen on the validation split's ADE-22 (docs/experiments.md): the longest
# that keeps make demo within its budget.
#   semoco-generator prepare-prediction --codec runs/demo/codec --corpus runs/demo/corpus \
#       --out runs/demo/predpackets
#   semoco-generator fit --config predictor_tiny --data.prediction_dir runs/demo/predpackets
seed_everything: 3407
# torch intra-op threads: a model this small runs faster on one thread than on two threads
# of a shared machine
threads: 1
model:
  preset: tiny
  generator:
    text_conditioned: false
    # BOS + 2,048 packets (no text positions)
    max_seq_len: 2049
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
  loss:
    lambda_code_ramp_steps: 30
  lr: 2.0e-3
  weight_decay: 0.1
  betas: [0.9, 0.95]
  warmup_steps: 6
  min_lr_ratio: 0.05
data:
  prediction_dir: runs/demo/predpackets
  batch_size: 16
  # one worker per process overlaps data with compute and needs one train shard per process
  num_workers: 0
  max_packets: 2048
  codec_id: null
  shuffle_buffer: 256
  bucket_batches: 8
  seed: 3407
trainer:
  accelerator: cpu
  devices: 1
  strategy: auto
  precision: 32-true
  max_steps: 2000
  gradient_clip_val: 1.0
  val_check_interval: 100
  check_val_every_n_epoch: null
  num_sanity_val_steps: 0
  log_every_n_steps: 10
  enable_model_summary: false
  default_root_dir: runs/demo/predictor
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/demo/predictor
      name: predictor_tiny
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
