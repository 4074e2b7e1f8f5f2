"""Gymnasium environments on the ``sim`` particle simulator.

Importing the package registers the task suite for ``gymnasium.make`` and, with native batched
vector envs, for ``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``:

- ``FORCE_ENV_IDS``: the tasks driven by control forces, ``particle_env/ParticleReach-v0``,
  ``ChainReach-v0``, ``VortexNav-v0`` (the first three, ``ENV_IDS``) and ``ChainLift-v0``;
- ``PICKER_ENV_IDS``: the manipulation tasks driven by pickers (``particle_env.pickers``),
  ``particle_env/RopeShape-v0`` and ``ClothFold-v0``;
- ``FIELD_ENV_IDS``: the tasks controlled through the scene itself (``particle_env.actuated``):
  ``particle_env/TornadoHerd-v0`` (move a tornado), ``MagnetSteer-v0`` (turn a magnetic
  field) and ``SoftWalker-v0`` (set spring muscles' rest lengths);
- ``SUITE_IDS``: all of them.

``particle_env.sb3`` adapts a vector env for Stable-Baselines3.
"""

from gymnasium.envs.registration import register, registry

from ._base import ParticleEnv, PhysicsDivergenceWarning
from .chain_lift import ChainLiftEnv, ChainLiftVectorEnv
from .chain_reach import ChainReachEnv, ChainReachVectorEnv
from .cloth_fold import ClothFoldEnv, ClothFoldVectorEnv
from .magnet_steer import MagnetSteerEnv, MagnetSteerVectorEnv
from .particle_reach import ParticleReachEnv, ParticleReachVectorEnv
from .rope_shape import RopeShapeEnv, RopeShapeVectorEnv
from .soft_walker import SoftWalkerEnv, SoftWalkerVectorEnv
from .tornado_herd import TornadoHerdEnv, TornadoHerdVectorEnv
from .vector import ParticleVectorEnv
from .vortex_nav import VortexNavEnv, VortexNavVectorEnv

ENV_IDS = ("particle_env/ParticleReach-v0", "particle_env/ChainReach-v0",
           "particle_env/VortexNav-v0")
# ENV_IDS: the first three tasks, as before
CHAIN_LIFT_ID = "particle_env/ChainLift-v0"
FORCE_ENV_IDS = (*ENV_IDS, CHAIN_LIFT_ID)
ROPE_SHAPE_ID = "particle_env/RopeShape-v0"
CLOTH_FOLD_ID = "particle_env/ClothFold-v0"
PICKER_ENV_IDS = (ROPE_SHAPE_ID, CLOTH_FOLD_ID)
TORNADO_HERD_ID = "particle_env/TornadoHerd-v0"
MAGNET_STEER_ID = "particle_env/MagnetSteer-v0"
SOFT_WALKER_ID = "particle_env/SoftWalker-v0"
FIELD_ENV_IDS = (TORNADO_HERD_ID, MAGNET_STEER_ID, SOFT_WALKER_ID)
SUITE_IDS = (*FORCE_ENV_IDS, *PICKER_ENV_IDS, *FIELD_ENV_IDS)

for _env_id, _module, _name in zip(
        ENV_IDS, ("particle_reach", "chain_reach", "vortex_nav"),
        ("ParticleReach", "ChainReach", "VortexNav"), strict=True):
    if _env_id not in registry:
        register(id=_env_id, entry_point=f"particle_env.{_module}:{_name}Env",
                 vector_entry_point=f"particle_env.{_module}:{_name}VectorEnv",
                 max_episode_steps=200)
if CHAIN_LIFT_ID not in registry:
    register(id=CHAIN_LIFT_ID, entry_point="particle_env.chain_lift:ChainLiftEnv",
             vector_entry_point="particle_env.chain_lift:ChainLiftVectorEnv",
             max_episode_steps=ChainLiftEnv.default_max_episode_steps)
if ROPE_SHAPE_ID not in registry:
    register(id=ROPE_SHAPE_ID, entry_point="particle_env.rope_shape:RopeShapeEnv",
             vector_entry_point="particle_env.rope_shape:RopeShapeVectorEnv",
             max_episode_steps=RopeShapeEnv.default_max_episode_steps)
if CLOTH_FOLD_ID not in registry:
    register(id=CLOTH_FOLD_ID, entry_point="particle_env.cloth_fold:ClothFoldEnv",
             vector_entry_point="particle_env.cloth_fold:ClothFoldVectorEnv",
             max_episode_steps=ClothFoldEnv.default_max_episode_steps)
for _env_id, _cls, _module in ((TORNADO_HERD_ID, TornadoHerdEnv, "tornado_herd"),
                               (MAGNET_STEER_ID, MagnetSteerEnv, "magnet_steer"),
                               (SOFT_WALKER_ID, SoftWalkerEnv, "soft_walker")):
    if _env_id not in registry:
        _name = _cls.__name__
        register(id=_env_id, entry_point=f"particle_env.{_module}:{_name}",
                 vector_entry_point=f"particle_env.{_module}:{_name.removesuffix('Env')}VectorEnv",
                 max_episode_steps=_cls.default_max_episode_steps)

__all__ = [
    "CHAIN_LIFT_ID",
    "CLOTH_FOLD_ID",
    "ENV_IDS",
    "FIELD_ENV_IDS",
    "FORCE_ENV_IDS",
    "MAGNET_STEER_ID",
    "PICKER_ENV_IDS",
    "ROPE_SHAPE_ID",
    "SOFT_WALKER_ID",
    "SUITE_IDS",
    "TORNADO_HERD_ID",
    "ChainLiftEnv",
    "ChainLiftVectorEnv",
    "ChainReachEnv",
    "ChainReachVectorEnv",
    "ClothFoldEnv",
    "ClothFoldVectorEnv",
    "MagnetSteerEnv",
    "MagnetSteerVectorEnv",
    "ParticleEnv",
    "ParticleReachEnv",
    "ParticleReachVectorEnv",
    "ParticleVectorEnv",
    "PhysicsDivergenceWarning",
    "RopeShapeEnv",
    "RopeShapeVectorEnv",
    "SoftWalkerEnv",
    "SoftWalkerVectorEnv",
    "TornadoHerdEnv",
    "TornadoHerdVectorEnv",
    "VortexNavEnv",
    "VortexNavVectorEnv",
]
