# The paper's Lite text-to-motion model (reference.md "Dual-axis generator"; paper
# "Dual-axis motion language model" and the supplementary generator details):
# temporal 12 x 768 (6 / 3 heads of 128, SwiGLU 2,048), code predictor 1,024 wide,
# 5 layers, 8 / 4 heads, FFN 3,072, bridge 768 -> 1,024; 188.0M trainable parameters
# with 2,048-D Flan-T5-XL features and 16 x 1,024 codebooks (the tables take their sizes
# from packets/meta.json and the text projection its width from the text store).
# Loss 1.5 CE(q_sem) + lambda_code SUM_i w_i CE(q_kin_i) + 1.0 BCE(EOS), lambda_code 0.3
# ramped from 0 over 5,000 steps; AdamW lr 2e-4, wd 0.01, betas (0.9, 0.95), 4,000
# warm-up steps + cosine, clip 1.0, bf16-mixed, batch 32 per process, 100,000 steps,
# seed 3407.
#   semoco-generator fit --config lite --data.packet_dir packets/ --data.text_store textfeats/
seed_everything: 3407
threads: null
model:
  preset: lite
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
  # The paper's layout (tab:sup-generator-training): 1 data-parallel process x batch 32 = global
  # batch 32, no gradient accumulation. On fewer GPUs keep the global batch with gradient
  # accumulation: devices x data.batch_size x accumulate_grad_batches = 32.
  devices: 1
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
  default_root_dir: runs/generator/lite
  logger:
    class_path: lightning.pytorch.loggers.CSVLogger
    init_args:
      save_dir: runs/generator/lite
      name: lite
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
