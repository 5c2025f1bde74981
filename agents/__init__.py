"""Learning agents for MicroHand-v0 and the planner as their expert (DESIGN §5).

- :class:`PlannerExpert`: the optimal planner as a closed-loop policy.
- :func:`record_expert_dataset`, :func:`load_demonstrations`: Minari demonstrations.
- :class:`BCPolicy`, :func:`train_bc`: behaviour cloning with masked logits.
- :func:`load_agent_config`, :func:`train`: rl-zoo3-style hyper-parameter files and training
  (BC, MaskablePPO, BC-initialised MaskablePPO, PPO, DQN).
- :func:`load_agent`, :func:`evaluate_agents`: saved agents against the planner.

Also home of the ``micromanip`` command line, which gathers the commands of every package.
Torch, stable-baselines3 and Minari are imported when first used (the ``agents`` extra).
"""

from .bc import BCConfig, BCPolicy, flatten_observation, pretrain_maskable_ppo, train_bc
from .demos import Demonstrations, dataset_id_for, load_demonstrations, record_expert_dataset
from .evaluation import EVAL_OVERRIDES, EvalRow, GoalSet, evaluate_policy, make_eval_env, planner_policy
from .expert import PlannerExpert
from .hyperparams import ALGORITHMS, AgentConfig, load_agent_config
from .report import evaluate_agents, markdown_table
from .runs import LoadedAgent, load_agent
from .training import TrainResult, train

__all__ = [
    "ALGORITHMS",
    "EVAL_OVERRIDES",
    "AgentConfig",
    "BCConfig",
    "BCPolicy",
    "Demonstrations",
    "EvalRow",
    "GoalSet",
    "LoadedAgent",
    "PlannerExpert",
    "TrainResult",
    "dataset_id_for",
    "evaluate_agents",
    "evaluate_policy",
    "flatten_observation",
    "load_agent",
    "load_agent_config",
    "load_demonstrations",
    "make_eval_env",
    "markdown_table",
    "planner_policy",
    "pretrain_maskable_ppo",
    "record_expert_dataset",
    "train",
    "train_bc",
]
