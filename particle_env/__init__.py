"""Gymnasium environments on the ``sim`` particle simulator.

Importing the package registers ``particle_env/ParticleReach-v0``, ``particle_env/ChainReach-v0``
and ``particle_env/VortexNav-v0`` for ``gymnasium.make`` and, with native batched vector envs,
for ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``. ``particle_env.sb3``
adapts a vector env for Stable-Baselines3.
"""

from gymnasium.envs.registration import register, registry

from ._base import ParticleEnv, PhysicsDivergenceWarning
from .chain_reach import ChainReachEnv, ChainReachVectorEnv
from .particle_reach import ParticleReachEnv, ParticleReachVectorEnv
from .vector import ParticleVectorEnv
from .vortex_nav import VortexNavEnv, VortexNavVectorEnv

ENV_IDS = ("particle_env/ParticleReach-v0", "particle_env/ChainReach-v0",
           "particle_env/VortexNav-v0")

for _env_id, _module, _name in zip(
        ENV_IDS, ("particle_reach", "chain_reach", "vortex_nav"),
        ("ParticleReach", "ChainReach", "VortexNav"), strict=True):
    if _env_id not in registry:
        register(id=_env_id, entry_point=f"particle_env.{_module}:{_name}Env",
                 vector_entry_point=f"particle_env.{_module}:{_name}VectorEnv",
                 max_episode_steps=200)

__all__ = [
    "ENV_IDS",
    "ChainReachEnv",
    "ChainReachVectorEnv",
    "ParticleEnv",
    "ParticleReachEnv",
    "ParticleReachVectorEnv",
    "ParticleVectorEnv",
    "PhysicsDivergenceWarning",
    "VortexNavEnv",
    "VortexNavVectorEnv",
]
