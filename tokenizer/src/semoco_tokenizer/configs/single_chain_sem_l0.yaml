# Ablation (tokenizer table, row 2; semantic-branch table, "layer 0"): one 16-level RVQ,
# semantic loss on level 0.
#
# Paper appendix "SeMoCo Architecture and Training Details": AdamW, weight decay
# 1e-4, betas (0.9, 0.95), 500 linear warm-up steps then cosine decay, gradient
# clipping 1.0, bf16, seed 3407, batch 1,024 per process on 8 processes (DDP);
# 64-record windows, stride 32, at most 4 per clip; best-validation checkpoint.
# Every ablation config (single_chain*.yaml, split_nosem.yaml) matches this one
# in everything but `model.codec` and the run's output folder.
#
# Deviations (the paper does not give these): peak learning rate 2e-4, 100,000
# steps, cosine to 0, validation every 2,000 steps, 8 DataLoader workers.
#
#   semoco-tokenizer fit --config single_chain_sem_l0.yaml --data.corpus_dir runs/corpus \
#       --model.teacher_dir runs/teacher
# Resume exactly (weights, codebooks and EMA state, optimiser, schedule, RNG, data position):
#   semoco-tokenizer fit --config single_chain_sem_l0.yaml ... --ckpt_path runs/tokenizer/single_chain_sem_l0/version_0/checkpoints/last.ckpt
seed_everything: 3407
threads: null
model:
  preset: paper
  codec:
    quantizer: single_chain
    semantic_loss: true
    semantic_levels: [0]
  teacher_dir: runs/teacher
  lr: 2.0e-4
  weight_decay: 1.0e-4
  betas: [0.9, 0.95]
  warmup_steps: 500
  min_lr_ratio: 0.0
  codebook_log_every_n_steps: 50
data:
  corpus_dir: runs/corpus
  batch_size: 1024
  num_workers: 8
  window: 64
  stride: 32
  max_windows: 4
  shuffle_buffer: 20000
  val_batch_size: 1024
  seed: 3407
trainer:
  accelerator: gpu
  devices: 8
  num_nodes: 1
  strategy: ddp
  precision: bf16-mixed
  max_steps: 100000
  gradient_clip_val: 1.0
  val_check_interval: 2000
  check_val_every_n_epoch: null
  log_every_n_steps: 50
  default_root_dir: runs/tokenizer/single_chain_sem_l0
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/tokenizer
      name: single_chain_sem_l0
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
