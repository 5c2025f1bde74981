# DQN (stable-baselines3), no action masks: `micromanip train configs/agents/dqn.yml`.
# Same training environment as PPO (infeasible actions are penalised no-ops).
MicroHand-v0:
  n_timesteps: !!float 3e5
  policy: MultiInputPolicy
  n_envs: 1
  env_kwargs:
    object: b
    reward_mode: dense
    success_bonus: 5.0
    infeasible_action: noop
    infeasible_penalty: 0.1
    max_episode_steps: 16
  buffer_size: 100000
  learning_starts: 5000
  batch_size: 128
  learning_rate: !!float 1e-4
  gamma: 0.99
  train_freq: 4
  gradient_steps: 1
  target_update_interval: 2000
  exploration_fraction: 0.3
  exploration_final_eps: 0.05
  policy_kwargs:
    net_arch: [256, 256]
    features_extractor_class: bounds_scaled
  eval_freq: 10000
  eval_episodes: 50
  checkpoint_freq: 50000
