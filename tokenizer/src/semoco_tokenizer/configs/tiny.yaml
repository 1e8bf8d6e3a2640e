# A SeMoCo that trains on two CPU cores in a few minutes (demo corpus, tests).
# Same topology, objective, optimiser and schedule as semoco.yaml (16 codes per
# packet, stride 4, dilated residual blocks, EMA codebooks, quantizer dropout
# 0.2, AdamW (0.9, 0.95) with warm-up + cosine, clip 1.0, seed 3407); smaller
# width (64), codebooks of 64 entries, batch 32, 2,400 steps, float32 on the CPU.
# Steps: as many as keep the demo's tokenizer stage (fit + export) within its 10 minutes on two cores:
# the last 2,000-step demo run took 693 s for it (0.32 - 0.34 s a step measured, the machine's speed
# varies by a quarter from run to run; 0.25 s of compute + 0.07 s of data read in the same process,
# Lightning's simple profiler; a DataLoader worker beside one compute thread, or two DDP processes of
# one thread each, train no faster on two cores). 1,600 steps: 538 s in the demo, and every split's
# MPJPE as at 2,000 (validation synthetic / real 50.5 / 60.1 mm against 51.2 / 60.8; README, "What
# make demo does"). Bigger codecs at 1,600 steps, one thread, one seed, validation: width 96 51.1 /
# 55.3, width 128 53.6 / 58.4, latent and code width 128 54.5 / 59.3, 256 63.2 / 65.2 (this lr and
# schedule): none pays in this budget, so width 64 and latent 64 stay. Twice the budget (3,200 steps,
# one thread, about 16 minutes, outside the demo) does pay: width 64 41.9 / 52.2, width 96 37.7 / 58.0.
# Learning rate at 1,600 steps (one thread): 2e-3 51.4 / 61.9, 4.5e-3 56.6 / 61.4 against 3e-3's
# 50.5 / 60.1 (two threads): 3e-3 stays.
# Augmentation (issue 9), 600 steps, one seed, MPJPE-22 on the validation clips as they
# are / turned by a random yaw: none 57.3 / 194.8 mm; heading + real windows oversampled +
# root-rotation L1 57.3 -> 60.5 / 75.0 (the codec now reproduces any heading; without the
# root-rotation term it outputs one heading whatever the input). Used here. Mirroring
# measured neutral (README, "Commands") and stays off.
# Pose augmentation (issue 9): half the training windows get smooth random upper-body offsets
# (semoco_motion.augment.pose_jitter). 600 steps, MPJPE-22 on validation, real (the held-out last 6.9 s of
# CMU 01_01) / synthetic: none 73.1 / 69.6 mm; pose_augment 0.5: 67.1 / 66.4; 1.0: 68.6 / 76.1;
# 0.5 at angle scale 1.5: 64.0 / 71.5; 0.5 with dropout 0: 65.1 / 65.4 (used here: the tiny codec
# underfits, so the paper's dropout 0.2 only slows it); 0.5 at width 96: 68.4 / 66.3 (no gain);
# 0.5 with the legs jittered too (pose_augment_legs): 69.0 / 68.5 (off); lr 5e-3: 78.6 / 75.1; batch 16
# x 1,200 steps (the same compute): 70.8 / 64.9; rotation_std_floor 0.05 / 0.1: 65.0 / 65.9, 64.6 / 66.7.
# Run-to-run noise: these settings on one thread instead of two (only the float summation order
# differs) gave 69.0 / 66.4, so differences under about 4 mm real / 1 mm synthetic are noise there.
# Normalisation floor (issue 9): the real validation window above comes from the recording the codec
# trains on, so it cannot show how a recording the codec has never seen fares. Measured instead on a
# corpus with all of CMU 01_01 in validation and no real motion in training (600 steps, one thread,
# MPJPE-22 unseen 01_01 / synthetic validation, seeds 3407 and 1): no floor 84.8 / 61.5 and 98.6 / 63.7;
# rotation_std_floor 0.05: 94.6 / 61.6 (one seed); 0.1: 75.1 / 61.3 and 78.7 / 66.8; 0.2: 71.5 / 63.1
# and 74.6 / 65.3 (used here: 18.6 mm better on the unseen recording over the two seeds); 0.3: 83.0 /
# 61.7 (one seed).
# Loss (issue 9): the paper's joint L1 reads positions with the window's integrated root path in them,
# so the pose shares its gradient with the path. loss.local_joints (not the paper's) adds the same L1 on
# pelvis-aligned positions, the pose alone as MPJPE reads it. MPJPE-22 on validation, synthetic / real
# window, seed 3407, one thread. 600 steps: without 64.1 / 65.5 mm; local_joints 1: 53.0 / 58.4, 2: 50.8
# / 56.1, 4: 50.0 / 58.7, 8: 53.0 / 58.6; loss.records (L1 on the normalised records) 0.1: 58.8 / 61.8,
# 1.0: 66.3 / 58.4; local 1 + records 0.1: 52.5 / 61.3. 1,600 steps: local_joints 2: 34.5 / 52.4 (seed
# 1: 34.2 / 52.4) against the codec without it, 50.5 / 60.1; + loss.root_path (L1 on the root joint's
# path) 0.3 / 1 / 3: 37.0 / 52.3, 41.5 / 52.9 (seed 1: 44.3 / 51.5), 47.2 / 55.1; local 4 + path 1:
# 41.5 / 51.9; width 96: local 2 34.8 / 55.0, local 2 + path 1 41.4 / 50.8. The root's own path error
# over whole synthetic validation clips (evaluate's root_error_mm) is noisy: 98 / 137 mm for local 2
# (seeds 1 / 3407), 66 / 120 with path 1, 96 without either. But local_joints alone makes the pose
# jitter (validation Jerk 344 -> 460 / 499 m/s^3, ground truth 137; FootSkate 0.033 -> 0.045 m/s): with
# the pose's own velocity and acceleration L1s (loss.local_velocity / local_acceleration) 1 / 0.5:
# 38.4 / 52.3 mm, Jerk 372, FootSkate 0.040; 4 / 2: 37.0 / 53.7 mm, Jerk 319, FootSkate 0.039. A full
# make demo on that codec (4 / 2) took the models on its packets far back (test: generator R@3 0.294 ->
# 0.204, FID 0.043 -> 0.116; predictor consensus ADE-22 0.451 / 0.334 -> 0.511 / 0.410 m from the start /
# inside, zero velocity 0.438 / 0.376), so these stay off. Used: local_joints 2, no path, record or
# pose-velocity term, width 64. On the floor's corpus above (all of CMU 01_01 unseen, 600 steps) local_joints 2
# leaves the unseen recording where it was (68.4 -> 68.2 mm; synthetic 60.0 -> 50.1), and neither
# pose_augment 1.0 (67.0) nor pose_augment_scale 1.5 (66.7) moves it past the noise.
# Body joints (issue 9): by joint count, the pose term's mean over 77 joints gives the 48 finger joints (on the
# arms) 62% of its gradient and the legs 13%; the feet were the worst joints (validation, synthetic, per
# joint: toes 71-80 mm, ankles 72-79, knees 60-63; their error grows with the foot's speed, 40-53 mm at
# rest, 160-170 at 3-5 m/s). loss.body_joints (not the paper's) adds the pose L1 on the 22 body joints
# alone. 1,600 steps, one thread, validation synthetic / real window, seeds 3407 and 1: local_joints 2 +
# body_joints 2: 31.7 / 45.9 and 30.2 / 48.3 mm against local_joints 2 alone, 34.5 / 52.4 and 34.2 / 52.4;
# the 77-joint error pays for it (in the demo, synthetic test MPJPE-77 44.3 against 39.0 mm), and so does
# the jitter (validation Jerk 529-553 against 465-499 m/s^3). On the corpus with all of CMU 01_01 unseen: synthetic 37.0 / 29.2 and
# the unseen recording 56.8 / 69.0 mm over the two seeds against 34.4 / 58.8 without (one seed): the
# unseen recording moves by more between seeds than between the settings. A full make demo on it: test
# 29.6 / 132.2 mm (the codec without it 32.6 / 142.8), the generator's R@3 0.294 -> 0.348, the predictor's
# consensus ADE-22 0.451 / 0.334 -> 0.463 / 0.358 m (README). Used: body_joints 2. body_joints 4 beside
# local_joints 2 (validation 26.9 / 44.9 and 28.9 / 47.6 mm over seeds 3407 / 1, MPJPE-77 41.9 / 44.8,
# Jerk 592 / 630) went through a full make demo: test 27.2 / 133.9 mm and MPJPE-77 39.5, but the
# generator on its packets fell to R@3 0.140 (seed 3407; 0.210 with seed 1) from body_joints 2's 0.348
# and 0.248 on two demo codecs (0.228 with a second generator seed; the second codec's teacher differs
# from the first's only in the last bits); its semantic code changes less often between packets (0.259
# against 0.289 and 0.274 of them) and carries less (4.83 against 5.05 and 4.97 bits on the training
# packets), and the generator leans on it (validation semantic cross-entropy 0.44 against 0.72) instead
# of the text; the predictor held (0.452 / 0.364 m against 0.463 / 0.358 and 0.463 / 0.423). So
# body_joints stays at 2. body_joints 4 without local_joints: 30.3 / 45.5 (MPJPE-77 59.9).
# Codebook size and decoder width (issue 9; MPJPE-22 validation synthetic / real window, one thread, seed
# 3407, against this config's demo codec 29.8 / 52.7): 1,600 steps, 256 entries 29.3 / 50.9, 1,024 (the
# paper's) 31.9 / 49.8: no gain past the noise, 64 stays. 600 steps: width 64 47.5 / 54.8, 128 44.4 /
# 56.9, 256 50.7 / 51.8; the decoder's last hidden layer 256 wide instead of 64 45.3 / 51.9 (a step 23%
# slower); a penalty holding the decoded 6D columns at length 1 (weight 0.1 / 1): 47.6 / 55.2, 47.2 /
# 50.6. records 0.1 at 1,600 steps: 30.7 / 45.4. None of them lets the decoder put a thigh behind
# the body, the pose these codecs miss (README, "What make demo does", stage 4).
# loss.body_joints_l2 (the squared body-joint error, the one mean-seeking term) does: 1,600 steps, weight
# 20 / 100: 24.1 / 21.6 mm synthetic, 44.4 / 39.2 real window, backward thighs -6 / -7 deg instead of
# +26, Jerk 792 / 1,233 against 498-545; seed 1: 23.9 / 22.9 and 41.9 / 38.1 mm (without it, two seeds:
# 30.7 / 47.4). Its jitter paid back by the pose's velocity and acceleration L1s (seed 3407, weight 100):
# local_velocity / local_acceleration 1 / 0.5: 22.7 / 39.1 mm, Jerk 1,126; 4 / 2: 22.1 / 37.9 mm, Jerk
# 777, root path 192 mm; 8 / 4: 23.3 / 39.0, Jerk 714; weight 200 with 4 / 2: 23.3 / 37.4, Jerk 944.
# Used: body_joints_l2 100, local_velocity 4, local_acceleration 2 (a full make demo, README stage 4).
# With it more steps pay again (without it 2,400 steps had given 33.9 against 34.5 mm, below): 2,400
# steps, seeds 3407 / 1, one thread: 19.2 / 19.6 mm synthetic, 33.2 / 34.1 real window, Jerk 639 / 703,
# root path 116 / 182 mm, against 1,600 steps' 22.1 / 23.9, 37.9 / 39.1, 777 / 706, 192 / 186: used. In
# the demo 2,400 steps took 526 s with the export on two threads (1,600 took 312 s in the run before):
# within the stage's 10 minutes here, not on the slowest machine seen (538 s at 1,600 steps); there
# DEMO_TOKENIZER_STEPS=1600 make demo trains fewer.
# Tried and dropped here (same protocol, one seed): 2,400 steps without the body term, 33.9 / 52.0 mm
# (no gain on 1,600's 34.5 / 52.4: the error no longer falls past level 8 of the 15, 34.7 -> 34.5 mm);
# pose_augment_legs on the unseen-01_01 corpus 60.1 against 58.8 mm; a sub-pixel decoder upsampling (a
# packet-rate conv to four frames' channels, each frame its own weights) 46.3 / 53.3 mm.
#   semoco-tokenizer fit --config tiny.yaml --data.corpus_dir runs/demo/corpus \
#       --model.teacher_dir runs/demo/teacher
seed_everything: 3407
# torch intra-op threads. Measured on the two idle cores (batch 32, 60 steps): 0.28 s a step on one
# thread, 0.20 s on two (2,000 steps: about 7 minutes). On a machine where something else holds a core,
# two threads wait for each other (2.2 s a step measured under load): use --threads 1 there.
# Where the step went (one thread, 25 steps): 0.29 s = 0.16 backward + 0.12 forward + 0.02 data
# (Lightning's simple profiler); the PyTorch profiler put about 0.1 s of it in the backward of the
# forward kinematics' per-joint indexing, gone since FK runs a tree depth at a time (semoco_motion.kinematics).
# The loss takes its target joints from the batch (the reader's joints of the window, equal to 2 um) instead of
# materialising the target: two threads, batch 32, median of 10 alternating steps, 0.230 -> 0.197 s of compute.
# The reader adds its time in the same process (one worker with one compute thread hid none of it: 150 steps,
# 57 s against 60 s with two threads and no worker): 0.137 s a batch with the pose jitter window by window
# (6 ms a window, most of it the per-call overhead of materialisation and FK), 0.064 s since it jitters 32
# windows in one pass (semoco_motion.augment.pose_jitter.jitter_windows; the same batches bit for bit).
threads: 2
model:
  preset: tiny
  codec:
    # the tiny retrieval teacher (semoco_motion configs/retrieval/tiny.yaml) has a 64-D latent
    semantic_dim: 64
    # not the paper's (0): makes the heading learnable under heading_augment (README, "Commands")
    loss:
      root_rotation: 1.0
      # not the paper's (0): the pose's own gradient (see the loss note above)
      local_joints: 2.0
      # not the paper's (0): the same on the 22 body joints (see the body-joints note above)
      body_joints: 2.0
      # not the paper's (0): the squared body-joint error, and the pose's own velocity and
      # acceleration L1s against the jitter it brings (see the body_joints_l2 note above)
      body_joints_l2: 100.0
      local_velocity: 4.0
      local_acceleration: 2.0
    # not the paper's (0.2): see the pose-augmentation note above
    dropout: 0.0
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
  # every heading (a random yaw per window) and the real training recordings 96 windows each
  # per epoch (about 10% of the windows) instead of 4; validation windows are left as they are
  heading_augment: true
  pose_augment: 0.5
  # the spread of every 6D rotation channel at least 0.2 (not the paper's plain z-score: see above)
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
