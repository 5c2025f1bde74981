# MaskablePPO with the planner-shaped reward: `micromanip train configs/agents/maskable_ppo_planner.yml
# --algo maskable_ppo --env MicroHandGait-v0`. reward_mode "planner" adds the potential-based
# shaping γ·Φ(s') − Φ(s), Φ = −(the planner's optimal cost-to-go)/ρ, to the dense reward; the
# shaping's γ is PPO's. Φ costs a planner query per step and state (the batched env asks the
# planner for all of its copies in one call), which bounds the budget on 2 cores.
MicroHandGait-v0:
  n_timesteps: !!float 2e6
  policy: MultiInputPolicy
  n_envs: 64
  env_kwargs:
    object: b
    reward_mode: planner
    gamma: 0.995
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
# observation): `--env MicroHandParts-v0`. No batched twin (DummyVecEnv): one planner query per
# copy and step; each part's planner is built when the part first comes up.
MicroHandParts-v0:
  n_timesteps: !!float 1e5
  policy: MultiInputPolicy
  n_envs: 16
  env_kwargs:
    split: train
    num_parts: 100
    cache_size: 128
    reward_mode: planner
    gamma: 0.995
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
