# The paper's Base motion predictor (paper sup:motion-prediction; reference.md "Motion
# predictor"): the Base dual-axis model WITHOUT the text path (no text projection, no
# null-text token; 389,043,456 trainable parameters with 16 x 1,024 codebooks, the tables
# sized from the prediction cache's meta.json). Training examples are windows of corpus
# clips whose observed 0.5 s prefix (6 packets) was encoded by SeMoCo on its own
# (`semoco-generator prepare-prediction`); the prefix starts the causal history and gets
# no loss, the future is teacher-forced. Context 2,048 packets; AdamW lr 2.5e-4, wd 0.1,
# betas (0.9, 0.95), 1,000 warm-up steps + cosine, clip 1.0, bf16-mixed, seed 3407,
# 100,000 steps; the generator's loss (lambda_code ramp over 5,000 steps) and logging.
#   semoco-generator fit --config predictor_base --data.prediction_dir predpackets/
seed_everything: 3407
threads: null
model:
  preset: base
  generator:
    text_conditioned: false
    # BOS + 2,048 packets (no text positions)
    max_seq_len: 2049
  loss:
    lambda_code_ramp_steps: 5000
  lr: 2.5e-4
  weight_decay: 0.1
  betas: [0.9, 0.95]
  warmup_steps: 1000
  min_lr_ratio: 0.0
data:
  prediction_dir: runs/predpackets
  batch_size: 32
  # one worker per process overlaps data with compute and needs one train shard per process
  num_workers: 1
  max_packets: 2048
  codec_id: null
  shuffle_buffer: 1000
  bucket_batches: 16
  seed: 3407
trainer:
  # The paper is silent on the predictor's training layout (process count, global batch); this
  # config keeps batch 32 per process on every device and validates and checkpoints as the
  # generator's (every 1,000 steps; a checkpoint every 5,000 beside the best).
  accelerator: auto
  devices: auto
  num_nodes: 1
  strategy: ddp
  precision: bf16-mixed
  max_steps: 100000
  gradient_clip_val: 1.0
  val_check_interval: 1000
  check_val_every_n_epoch: null
  num_sanity_val_steps: 0
  log_every_n_steps: 50
  enable_model_summary: false
  default_root_dir: runs/predictor/base
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/predictor/base
      name: predictor_base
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
