# PPO (stable-baselines3) without action masks: `micromanip train configs/agents/ppo.yml`.
# Without masks an infeasible action is a penalised no-op here (an episode that ended on every
# infeasible action would almost never reach the lift and the final rotation to learn from);
# evaluation drops the object on an infeasible action, as for every agent.
MicroHand-v0:
  n_timesteps: !!float 3e5
  policy: MultiInputPolicy
  n_envs: 8
  env_kwargs:
    object: b
    reward_mode: dense
    success_bonus: 5.0
    infeasible_action: noop
    infeasible_penalty: 0.1
    max_episode_steps: 16
  n_steps: 64
  batch_size: 256
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  ent_coef: 0.03     # as MaskablePPO: the two differ only by the masks
  clip_range: 0.2
  policy_kwargs:
    net_arch: [256, 256]
    features_extractor_class: bounds_scaled
  eval_freq: 10000
  eval_episodes: 50
  checkpoint_freq: 50000
