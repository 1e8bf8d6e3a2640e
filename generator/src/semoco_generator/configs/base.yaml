# The paper's Base text-to-motion model (reference.md "Dual-axis generator"): temporal
# 24 x 1,024 (8 / 4 heads of 128, SwiGLU 2,730), the same code predictor as Lite
# (1,024 wide, 5 layers, 8 / 4 heads, FFN 3,072) with an identity bridge; 391.1M
# trainable parameters with 2,048-D Flan-T5-XL features and 16 x 1,024 codebooks.
# Objective, optimiser, schedule, precision, batch and steps as lite.yaml (the paper
# trains both with the same recipe).
#   semoco-generator fit --config base --data.packet_dir packets/ --data.text_store textfeats/
seed_everything: 3407
threads: null
model:
  preset: base
  generator:
    null_text_prob: 0.1
  loss:
    lambda_code_ramp_steps: 5000
  lr: 2.0e-4
  weight_decay: 0.01
  betas: [0.9, 0.95]
  warmup_steps: 4000
  min_lr_ratio: 0.0
data:
  packet_dir: runs/packets
  text_store: runs/textfeats
  batch_size: 32
  # one worker per process overlaps data with compute and needs one train shard per process
  num_workers: 1
  max_packets: 300
  max_text_tokens: 64
  uncaptioned: null_text
  # pairs: every caption of a clip is its own text-motion example each epoch (the paper's);
  # per_clip: one example per clip, its caption drawn per epoch (1/k of the exposure per caption)
  caption_sampling: pairs
  codec_id: null
  text_encoder_id: null
  shuffle_buffer: 1000
  bucket_batches: 16
  seed: 3407
trainer:
  accelerator: auto
  # The paper's layout (tab:sup-generator-training): 2 data-parallel processes x batch 32 = global
  # batch 64, no gradient accumulation. On fewer GPUs keep the global batch with gradient
  # accumulation: devices x data.batch_size x accumulate_grad_batches = 64 (e.g. on one GPU:
  # --trainer.devices 1 --trainer.accumulate_grad_batches 2).
  devices: 2
  num_nodes: 1
  strategy: ddp
  accumulate_grad_batches: 1
  precision: bf16-mixed
  max_steps: 100000
  gradient_clip_val: 1.0
  # validation every 1,000 steps (paper tab:sup-generator-training)
  val_check_interval: 1000
  check_val_every_n_epoch: null
  num_sanity_val_steps: 0
  log_every_n_steps: 50
  enable_model_summary: false
  default_root_dir: runs/generator/base
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/generator/base
      name: base
  callbacks:
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        monitor: val_loss
        mode: min
        save_top_k: 1
        save_last: true
        filename: best-{step:06d}
        auto_insert_metric_name: false
    # a checkpoint every 5,000 steps, all kept, beside the best one (paper tab:sup-generator-training)
    - class_path: lightning.pytorch.callbacks.ModelCheckpoint
      init_args:
        every_n_train_steps: 5000
        save_top_k: -1
        filename: step-{step:06d}
        auto_insert_metric_name: false
    - class_path: lightning.pytorch.callbacks.LearningRateMonitor
      init_args:
        logging_interval: step
    # Lightning's bar on a terminal, one log line every 30 s elsewhere (semoco_motion.train.progress)
    - class_path: semoco_motion.train.progress.ProgressLog
      init_args:
        every_s: 30
