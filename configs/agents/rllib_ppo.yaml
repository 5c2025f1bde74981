# RLlib PPO with action masking on MicroHand-v0, rl-zoo3 layout (keyed by environment id):
#   micromanip train-rllib configs/agents/rllib_ppo.yaml [--ray HEAD:6379] [--timesteps N] [--seed S]
# Names as in RLlib's PPOConfig. The environment is the one of maskable_ppo.yml (dense reward,
# success bonus 5, 16 steps), so the two trainings compare. Sampling runs in the env runners
# (Ray actors, anywhere on the cluster); the learner runs in the driver.
MicroHand-v0:
  n_timesteps: !!float 3e5  # environment steps
  env_kwargs:  # gym.make keyword arguments (MicroHandConfig fields, or config: a YAML path)
    object: b
    reward_mode: dense
    success_bonus: 5.0
    max_episode_steps: 16
  num_env_runners: 1  # Ray actors sampling episodes (0: sample in the driver)
  num_envs_per_env_runner: 8  # environment copies per runner
  num_cpus_per_env_runner: 1  # CPUs reserved per runner
  train_batch_size: 4096  # environment steps per iteration
  minibatch_size: 256  # steps per SGD minibatch
  num_epochs: 10  # SGD passes per batch
  lr: !!float 3e-4  # Adam learning rate
  gamma: 0.99  # discount
  lambda_: 0.95  # GAE λ
  clip_param: 0.2  # PPO ratio clip
  vf_clip_param: 10.0  # value-loss clip, reward units
  entropy_coeff: 0.01  # entropy bonus
  vf_loss_coeff: 0.5  # value-loss weight
  kl_coeff: 0.0  # KL penalty off (clipping only, as stable-baselines3's PPO)
  grad_clip: 0.5  # gradient-norm clip
  fcnet_hiddens: [256, 256]  # hidden layers of the policy and value networks
  fcnet_activation: tanh
  vf_share_layers: false
  checkpoint_every: 10  # iterations between checkpoints (0: only the final one)
