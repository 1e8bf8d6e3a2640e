# A SeMoCo that trains on two CPU cores in minutes (the demo corpus, tests).
# Same topology, objective, optimiser and schedule as semoco.yaml (16 codes per packet,
# stride 4, dilated residual blocks, EMA codebooks, quantizer dropout 0.2, AdamW (0.9, 0.95)
# with warm-up + cosine, clip 1.0, seed 3407); smaller width (64), 64-entry codebooks,
# batch 32, float32 on the CPU, and a fixed low-pass filter at the decoder's end (below). Beside
# the paper's loss it uses the optional terms below and heading and pose augmentation of the
# training windows, because the tiny codec underfits the pose and the few real recordings;
# docs/experiments.md gives the measurement behind each setting, docs/tokenizer.md what each
# term is. DEMO_TOKENIZER_STEPS=N make demo trains fewer steps.
#   semoco-tokenizer fit --config tiny.yaml --data.corpus_dir runs/demo/corpus \
#       --model.teacher_dir runs/demo/teacher
seed_everything: 3407
# torch intra-op threads: two on two idle cores; where something else holds a core, two threads
# wait for each other: use --threads 1 there
threads: 2
model:
  preset: tiny
  codec:
    # the tiny retrieval teacher (semoco_motion configs/retrieval/tiny.yaml) has a 64-D latent
    semantic_dim: 64
    # not the paper's (0): an L1 on the root-rotation channels, which makes the heading learnable
    # under heading_augment
    loss:
      root_rotation: 1.0
      # not the paper's (0): the joint L1 on pelvis-aligned positions, the pose's own gradient
      local_joints: 2.0
      # not the paper's (0): the same on the 22 body joints
      body_joints: 2.0
      # not the paper's (0): the squared body-joint error, and the pose's own velocity and
      # acceleration L1s against the jitter it brings
      body_joints_l2: 100.0
      local_velocity: 4.0
      local_acceleration: 2.0
    # not the paper's (0.2): the tiny codec underfits, so dropout only slows it
    dropout: 0.0
    # not the paper's (none): a fixed [1, 2, 1] low-pass over frames at the decoder's end, against
    # the frame-to-frame jitter of the nearest upsampling
    output_smoothing: [1.0, 2.0, 1.0]
  teacher_dir: runs/demo/teacher
  lr: 3.0e-3
  weight_decay: 1.0e-4
  betas: [0.9, 0.95]
  warmup_steps: 50
  min_lr_ratio: 0.05
  codebook_log_every_n_steps: 10
data:
  corpus_dir: runs/demo/corpus
  batch_size: 32
  num_workers: 0
  window: 64
  stride: 32
  max_windows: 4
  shuffle_buffer: 512
  seed: 3407
  # every heading (a random yaw per window), the upper body jittered on half the windows, and
  # the real training recordings 96 windows each per epoch instead of 4; validation windows are
  # left as they are
  heading_augment: true
  pose_augment: 0.5
  # the normalisation spread of every 6D rotation channel at least 0.2 (not the paper's plain
  # z-score), so that poses the synthetic data barely moves stay within reach of the decoder
  rotation_std_floor: 0.2
  oversample:
    mocap: 96
trainer:
  accelerator: cpu
  devices: 1
  strategy: auto
  precision: 32-true
  max_steps: 2400
  gradient_clip_val: 1.0
  val_check_interval: 100
  check_val_every_n_epoch: null
  num_sanity_val_steps: 0
  log_every_n_steps: 10
  enable_model_summary: false
  default_root_dir: runs/demo/tokenizer
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/demo/tokenizer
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
