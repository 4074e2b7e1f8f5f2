"""Stable-Baselines3 training and evaluation on the :mod:`particle_env` tasks.

- ``python -m train --env ParticleReach-v0 --algo ppo``: train with the tuned hyperparameters of
  ``train/configs/<env>.toml`` into a run folder ``runs/<env>-<algo>-<seed>-<time>/``.
- ``python -m train.evaluate RUN_OR_MODEL``: success rate, return and length against a random
  policy and a scripted controller on the same seeds; ``results.json``, a learning curve and a GIF.
"""
