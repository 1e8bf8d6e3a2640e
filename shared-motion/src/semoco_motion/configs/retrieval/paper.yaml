# TMR-SOMA at the paper's scale (SeMoCo.tex, sup:tmr-soma; reference.md "TMR-style retrieval model").
# text_width and text_encoder_id come from the text store (paper: Flan-T5-XL, 2,048-D tokens).
seed: 3407

model:
  latent_dim: 256
  num_layers: 6
  decoder_layers: 6
  num_heads: 4
  ff_dim: 1024
  dropout: 0.1
  temperature_init: 0.1

loss:
  recon: 1.0
  contrastive: 0.1
  latent: 1.0e-5
  kl: 1.0e-5
  cross_kl: 1.0e-5
  duplicate_cosine: 0.95

optim:
  lr: 1.0e-4
  weight_decay: 0.0
  betas: [0.9, 0.999]
  warmup_steps: 1000
  min_lr_ratio: 0.0

data:
  batch_size: 256        # per process
  max_seconds: 10.0
  num_workers: 8

module:
  val_gallery: 32
  freeze_decoder: false  # true only together with init_from (adapting a pretrained model)

checkpoint:
  every_n_steps: 5000

trainer:
  max_steps: 200000
  precision: bf16-mixed
  gradient_clip_val: 1.0
  val_check_interval: 1000
  check_val_every_n_epoch: null   # validate every 1,000 steps across epochs
  log_every_n_steps: 50
  accelerator: auto
  devices: auto
  strategy: auto
