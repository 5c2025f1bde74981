# MaskablePPO (sb3-contrib) on MicroHand-v0, rl-zoo3 layout: `micromanip train configs/agents/maskable_ppo.yml`.
# Dense reward; a success bonus of 5 makes every success worth more than any failure, so the
# return is maximised by the cheapest plan that reaches the goal. The expert needs 4 steps on
# object b: 16 steps leave room to gait.
MicroHand-v0:
  n_timesteps: !!float 3e5
  policy: MultiInputPolicy
  n_envs: 8
  env_kwargs:
    object: b
    reward_mode: dense
    success_bonus: 5.0
    max_episode_steps: 16
  n_steps: 64
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.03     # 0.01 settles on one grasp too early (84 % at 300k steps)
  clip_range: 0.2
  policy_kwargs:
    net_arch: [256, 256]
    features_extractor_class: bounds_scaled   # observation components mapped to [-1, 1]
  eval_freq: 10000
  eval_episodes: 50
  checkpoint_freq: 50000

# MicroHandGait-v0 (goals in ±4π, 240-step episodes), object b: `--env MicroHandGait-v0`. Dense reward;
# `--timesteps` sets the budget (the benchmark's target is 2 M steps).
MicroHandGait-v0:
  n_timesteps: !!float 2e6
  policy: MultiInputPolicy
  n_envs: 64         # batched (one numba call steps all 64); n_envs × n_steps = 2048 as with 8 × 256
  env_kwargs:
    object: b
    reward_mode: dense
  n_steps: 32
  batch_size: 512
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.02
  clip_range: 0.2
  policy_kwargs:
    net_arch: [256, 256]
    features_extractor_class: bounds_scaled
  eval_freq: 20000
  eval_episodes: 50
  checkpoint_freq: 100000

# MicroHandParts-v0, the training pool of 100 parts (the shape encoding is part of the
# observation): `--env MicroHandParts-v0`. Dense reward; no batched twin (DummyVecEnv); the
# parts env's own episode length (240 steps).
MicroHandParts-v0:
  n_timesteps: !!float 1e5
  policy: MultiInputPolicy
  n_envs: 16         # n_envs × n_steps = 2048 as in the gait entry
  env_kwargs:
    split: train
    num_parts: 100
    cache_size: 128
    reward_mode: dense
  n_steps: 128
  batch_size: 512
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.02
  clip_range: 0.2
  policy_kwargs:
    net_arch: [256, 256]
    features_extractor_class: bounds_scaled
  eval_freq: 20000
  eval_episodes: 50
  checkpoint_freq: 100000
