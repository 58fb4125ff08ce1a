# The recipe of the shipped level-0 skill G0 (policies/level0): partition C, level 0 (starts: the
# straight rope and its random-curve variants), 30,000 hindsight-labelled random curves of prior data
# and 3,000 behaviour-cloning steps before SAC, and softened penalties for a curve that leaves the
# state as it was (-0.05) or goes to another state (-0.25). Its run: seed 0, 2 workers, stopped by
# its time limit after 54,378 curves (policies/MANIFEST.json).
#   knot train --config recipes/skills-C-level0.yaml --steps 54378 --seed 0 --workers 2 --out runs/C-long
partition: C
level: 0
train:
  M: 7
  reward_goal: 1.0
  reward_stay: -0.05
  reward_other: -0.25
  reward_lost: null
  n_envs: 8
  her: true
  augment: true
  random_steps: 1000
  random_frac: 0.2
  buffer_capacity: 300000
  archive_cap: 200
  archive_max_crossings: 6
  level0_variants: 48
  eval_every: 6000
  eval_episodes: 64
  checkpoint_every: 2000
  checkpoint_seconds: 300.0
  save_buffers: true
  log_seconds: 10.0
  rolling: 200
  torch_threads: 1
  prior_curves: 30000
  prior_ratio: 0.5
  bc_steps: 3000
sac:
  hidden: [256, 256]
  actor_lr: 0.001
  critic_lr: 0.001
  alpha_lr: 0.001
  gamma: 0.95
  tau: 0.005
  batch_size: 256
  learning_starts: 500
  utd: 2.0
  sequential_update: false
  n_critics: 2
  init_alpha: 0.1
  autotune: true
  target_entropy: -2.0
  log_std_min: -5.0
  log_std_max: 2.0
  bf16_matmul: null
