# MaskablePPO initialised by behaviour cloning: `micromanip train configs/agents/bc_maskable_ppo.yml`.
# Its actor is first trained by BC on the planner's demonstrations (masked log-likelihood) and
# its critic on their returns-to-go, then PPO fine-tunes both with a smaller step and no
# entropy bonus, so that the first updates keep the cloned behaviour. The rewards are those the
# dataset was recorded with (the environment's defaults: dense, success bonus 10), so the
# critic's pre-training targets are this environment's returns.
MicroHand-v0:
  n_timesteps: !!float 1e5
  policy: MultiInputPolicy
  n_envs: 8
  env_kwargs:
    object: b
    max_episode_steps: 16
  bc_pretrain:
    dataset: micromanip/b/astar-expert-v0
    epochs: 100
    batch_size: 256
    learning_rate: !!float 1e-3
    value_coef: 0.5
  n_steps: 64
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  ent_coef: 0.0
  clip_range: 0.1
  policy_kwargs:
    net_arch: [256, 256]
    features_extractor_class: bounds_scaled
  eval_freq: 10000
  eval_episodes: 50
  checkpoint_freq: 50000

# MicroHandGait-v0, object b: `micromanip tasks demos --task gait-b` first, then `--env MicroHandGait-v0`.
MicroHandGait-v0:
  n_timesteps: !!float 2e6
  policy: MultiInputPolicy
  n_envs: 64         # batched (one numba call steps all 64); n_envs × n_steps = 2048 as with 8 × 256
  env_kwargs:
    object: b
  bc_pretrain:
    dataset: micromanip/gait-b/astar-expert-v0
    epochs: 20
    batch_size: 256
    learning_rate: !!float 1e-3
    value_coef: 0.5
  n_steps: 32
  batch_size: 512
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  ent_coef: 0.0
  clip_range: 0.1
  policy_kwargs:
    net_arch: [256, 256]
    features_extractor_class: bounds_scaled
  eval_freq: 20000
  eval_episodes: 50
  checkpoint_freq: 100000

# MicroHandParts-v0, the training pool of 100 parts (the BC rows' pool; the shape encoding is part
# of the observation): `micromanip tasks demos --task parts` first, then `--env MicroHandParts-v0`.
# The parts env has no batched twin (DummyVecEnv); its own episode length (240 steps).
MicroHandParts-v0:
  n_timesteps: !!float 1e5
  policy: MultiInputPolicy
  n_envs: 16         # n_envs × n_steps = 2048 as in the gait entry
  env_kwargs:
    split: train
    num_parts: 100
    cache_size: 128
  bc_pretrain:
    dataset: micromanip/parts/astar-expert-v0
    epochs: 20
    batch_size: 256
    learning_rate: !!float 1e-3
    value_coef: 0.5
  n_steps: 128
  batch_size: 512
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  learning_rate: !!float 1e-4
  ent_coef: 0.0
  clip_range: 0.1
  policy_kwargs:
    net_arch: [256, 256]
    features_extractor_class: bounds_scaled
  eval_freq: 20000
  eval_episodes: 50
  checkpoint_freq: 100000
