"""Per-env hyperparameters, RL Zoo style: one TOML file per env under ``train/configs/`` with a
table per algorithm (``[ppo]``, ``[sac]``; RLlib's in ``[rllib_ppo]``, ``[rllib_sac]``, see
``train.rllib_engine``; a sweep's search space in ``[sweep]``, see ``train.sweep``). Keys of an
SB3 table:

- ``n_envs``, ``timesteps``: defaults for ``--n-envs`` and ``--timesteps``.
- ``eval_freq`` (total env steps between evaluations), ``eval_episodes``, ``eval_envs``.
- ``normalize``: ``VecNormalize`` arguments (its ``gamma`` defaults to the model's), or false.
- ``env_kwargs``: constructor arguments of the env.
- ``model``: keyword arguments of the SB3 algorithm; ``model.policy_kwargs.activation_fn`` is
  a name ("tanh", "relu") resolved to the ``torch.nn`` class.
"""

from __future__ import annotations

import copy
import sys
from pathlib import Path
from typing import Any

from torch import nn

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 needs the tomli backport
    import tomli as tomllib

CONFIG_DIR = Path(__file__).with_name("configs")
ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU,
                                           "leaky_relu": nn.LeakyReLU}
DEFAULTS: dict[str, Any] = {"n_envs": 8, "timesteps": 100_000, "eval_freq": 20_000,
                            "eval_episodes": 20, "eval_envs": 10, "normalize": {},
                            "env_kwargs": {}, "model": {}}


def config_path(env: str) -> Path:
    """The default config file of ``env`` (short id, e.g. ``ParticleReach-v0``)."""
    return CONFIG_DIR / f"{env}.toml"


def load_table(path: Path, name: str) -> dict[str, Any]:
    """The table ``[name]`` of the TOML file ``path`` (``KeyError`` naming the tables it has)."""
    with open(path, "rb") as fh:
        tables = tomllib.load(fh)
    if name not in tables:
        raise KeyError(f"{path} has no [{name}] table; it has {sorted(tables)}")
    return copy.deepcopy(tables[name])


def load_config(path: Path, algo: str) -> dict[str, Any]:
    """The ``[algo]`` table of ``path`` over ``DEFAULTS`` (a plain, JSON-serialisable dict)."""
    cfg = copy.deepcopy(DEFAULTS)
    cfg.update(load_table(path, algo))
    return cfg


def model_kwargs(cfg: dict[str, Any]) -> dict[str, Any]:
    """The algorithm's keyword arguments with names such as ``activation_fn`` resolved."""
    kwargs = copy.deepcopy(cfg["model"])
    pk = kwargs.get("policy_kwargs", {})
    if isinstance(pk.get("activation_fn"), str):
        pk["activation_fn"] = ACTIVATIONS[pk["activation_fn"]]
    if pk:
        kwargs["policy_kwargs"] = pk
    return kwargs
