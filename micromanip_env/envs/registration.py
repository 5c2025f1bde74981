"""Registration of the environments with Gymnasium, in one place, with string entry points.

``import micromanip_env`` runs this, so ``gym.make("MicroHand-v0")`` works after the import and
``gym.make("micromanip_env:MicroHand-v0")`` works without it (Gymnasium imports the module
named before the colon), also in spawned subprocesses and for Minari.

====================  ===========  ===========================================
id                    reward       notes
====================  ===========  ===========================================
``MicroHand-v0``      dense        ``reward_mode="sparse"|"planner"`` switches
``MicroHandSparse-v0``  sparse     goal-conditioned, for HER
``MicroHandGait-v0``  dense        goals in ±4π: plans need finger gaits
``MicroHandParts-v0``  dense       a new procedural (or user) part per reset
====================  ===========  ===========================================
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym

__all__ = ["ENTRY_POINT", "ENTRY_POINTS", "ENV_IDS", "VECTOR_ENTRY_POINT", "register_envs"]

ENTRY_POINT = "micromanip_env.envs.micro_hand:MicroHandEnv"
#: ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``: N environments
#: stepped together by compiled kernels (:class:`~micromanip_env.envs.vector.MicroHandVectorEnv`)
VECTOR_ENTRY_POINT = "micromanip_env.envs.vector:MicroHandVectorEnv"

#: id -> keyword arguments fixed by the id (overridable in ``gym.make``)
ENV_IDS: dict[str, dict[str, Any]] = {
    "MicroHand-v0": {},
    "MicroHandSparse-v0": {"reward_mode": "sparse"},
    "MicroHandGait-v0": {},
    "MicroHandParts-v0": {},
}

#: id -> (entry point, vector entry point) of the ids with classes of their own (the others
#: use :data:`ENTRY_POINT` and :data:`VECTOR_ENTRY_POINT`)
ENTRY_POINTS: dict[str, tuple[str, str]] = {
    "MicroHandGait-v0": ("micromanip_env.envs.gait:MicroHandGaitEnv",
                         "micromanip_env.envs.gait:MicroHandGaitVectorEnv"),
    "MicroHandParts-v0": ("micromanip_env.envs.parts_env:MicroHandPartsEnv",
                          "micromanip_env.envs.parts_env:MicroHandPartsVectorEnv"),
}


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` not registered yet. Episodes are truncated by the
    environment itself (its ``max_episode_steps`` field), so no ``TimeLimit`` is added."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gym.registry:
            entry, vector_entry = ENTRY_POINTS.get(env_id, (ENTRY_POINT, VECTOR_ENTRY_POINT))
            gym.register(id=env_id, entry_point=entry, vector_entry_point=vector_entry, kwargs=dict(kwargs))


register_envs()
