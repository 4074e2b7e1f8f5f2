"""Command line of the reports: ``python -m sim.bench REPORT [options]``."""

from __future__ import annotations

import importlib
import sys

REPORTS = {
    "speed": "sim.bench.speed",
    "accuracy": "sim.bench.accuracy",
    "stability": "sim.bench.stability",
    "coldstart": "sim.bench.coldstart",
    "handwritten": "sim.bench.handwritten",
}


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] not in REPORTS:
        print(f"usage: python -m sim.bench {{{','.join(REPORTS)}}} [--quick] [--help]")
        return 2
    module = importlib.import_module(REPORTS[argv[0]])
    return int(module.main(argv[1:]) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
