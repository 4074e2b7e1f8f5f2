"""Timing on a shared machine: every measurement once per round, in turn, medians over rounds.

Busy spells on this machine last seconds to minutes and slow everything 1.2-1.8x. Timed one
after another, a spell decides whole measurements; timed once per round, in turn, it costs a
few rounds of every measurement, and the medians over the rounds ignore it. Ratios of two
measurements are best taken round by round (``paired_ratio``): both saw the same machine.
"""

from __future__ import annotations

import statistics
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
