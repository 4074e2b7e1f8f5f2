"""Timing on a shared machine: every measurement once per round, in turn, medians over rounds.

Busy spells on this machine last seconds to minutes and slow everything 1.2-1.8x. Timed one
after another, a spell decides whole measurements; timed once per round, in turn, it costs a
few rounds of every measurement, and the medians over the rounds ignore it. Ratios of two
measurements are best taken round by round (``paired_ratio``): both saw the same machine.
"""

from __future__ import annotations

import compileall
import os
import statistics
import subprocess
import sys
import textwrap
from collections.abc import Callable
from typing import TypeVar

K = TypeVar("K")


def interleaved(timers: dict[K, Callable[[], float]], repeats: int) -> dict[K, list[float]]:
    """Every timer's result in every round, the timers run once per round in turn, after one
    round of warm-up."""
    out: dict[K, list[float]] = {key: [] for key in timers}
    for rep in range(repeats + 1):
        for key, timed in timers.items():
            value = timed()
            if rep:
                out[key].append(value)
    return out


def paired_ratio(num: list[float], den: list[float]) -> float:
    """Median over rounds of num / den, the two measured in the same rounds."""
    return statistics.median(a / b for a, b in zip(num, den, strict=True))


def precompile() -> bool:
    """Write the bytecode of ``sim`` and (if installed) ``particle_env``, as ``pip install``
    does; False where a folder cannot be written."""
    import sim

    folders = [os.path.dirname(sim.__file__)]
    try:
        import particle_env
        folders.append(os.path.dirname(particle_env.__file__))
    except ImportError:
        pass
    return all(compileall.compile_dir(folder, quiet=2) for folder in folders)


_PRECOMPILED: list[bool] = []  # precompile's result, once per process


def fresh_process(snippet: str, cache_dir: str | None) -> list[float]:
    """The numbers ``snippet`` prints on its last line, run in a new interpreter with
    ``cache_dir`` as numba's cache (None: the default one; the generated kernels of
    ``sim.kernels.specialise`` go there too), as a user's process would run it: with the
    bytecode of ``sim`` and ``particle_env`` written first (``precompile``, once per process)
    and Python's default of writing bytecode (``PYTHONDONTWRITEBYTECODE`` dropped), so that a
    warm run reads the bytecode of the kernel modules generated for its scene, as a user's
    second run does."""
    if not _PRECOMPILED:
        _PRECOMPILED.append(precompile())
    env = dict(os.environ)
    if cache_dir is not None:
        env["NUMBA_CACHE_DIR"] = cache_dir
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(snippet)], env=env,
                         check=True, capture_output=True, text=True)
    return [float(v) for v in out.stdout.strip().splitlines()[-1].split()]
