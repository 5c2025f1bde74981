"""Registration of the environments with Gymnasium, in one place, with string entry points.

``import micromanip_env`` runs this, so ``gym.make("MicroHand-v0")`` works after the import and
``gym.make("micromanip_env:MicroHand-v0")`` works without it (Gymnasium imports the module
named before the colon), also in spawned subprocesses and for Minari.

====================  ===========  ===========================================
id                    reward       notes
====================  ===========  ===========================================
``MicroHand-v0``      dense        ``reward_mode="sparse"|"planner"`` switches
``MicroHandSparse-v0``  sparse     goal-conditioned, for HER
====================  ===========  ===========================================
"""

from __future__ import annotations

import gymnasium as gym

__all__ = ["ENTRY_POINT", "ENV_IDS", "VECTOR_ENTRY_POINT", "register_envs"]

ENTRY_POINT = "micromanip_env.envs.micro_hand:MicroHandEnv"
#: ``gym.make_vec(id, num_envs=N, vectorization_mode="vector_entry_point")``: N environments
#: stepped together by compiled kernels (:class:`~micromanip_env.envs.vector.MicroHandVectorEnv`)
VECTOR_ENTRY_POINT = "micromanip_env.envs.vector:MicroHandVectorEnv"

#: id -> keyword arguments fixed by the id (overridable in ``gym.make``)
ENV_IDS: dict[str, dict[str, str]] = {
    "MicroHand-v0": {},
    "MicroHandSparse-v0": {"reward_mode": "sparse"},
}


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` not registered yet. Episodes are truncated by the
    environment itself (its ``max_episode_steps`` field), so no ``TimeLimit`` is added."""
    for env_id, kwargs in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=ENTRY_POINT, vector_entry_point=VECTOR_ENTRY_POINT,
                         kwargs=dict(kwargs))


register_envs()
