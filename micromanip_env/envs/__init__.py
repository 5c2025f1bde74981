"""The Gymnasium environment ``MicroHand-v0`` (DESIGN §4) and its configuration."""

from .config import MicroHandConfig
from .micro_hand import MicroHandEnv
from .registration import ENV_IDS, register_envs
from .vector import MicroHandVectorEnv, sample_masked_actions

__all__ = ["ENV_IDS", "MicroHandConfig", "MicroHandEnv", "MicroHandVectorEnv", "register_envs", "sample_masked_actions"]
