# Behaviour cloning from the planner's demonstrations: `micromanip train configs/agents/bc.yml`.
# Record the dataset first: `micromanip demos --env MicroHand-v0 --object b --episodes 500 --seed 0`.
# An MLP over the flattened observation (scaled from the space's bounds to [-1, 1]) with
# masked logits; `env_kwargs` is the environment the policy is evaluated in.
MicroHand-v0:
  dataset: micromanip/b/astar-expert-v0
  env_kwargs:
    object: b
  hidden_sizes: [256, 256]
  epochs: 300
  batch_size: 256
  learning_rate: !!float 1e-3
  weight_decay: !!float 1e-4
  validation_fraction: 0.1
  eval_episodes: 50
