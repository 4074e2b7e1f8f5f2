"""The README's commands and example stay true."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def _blocks(lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", README, flags=re.S)


def test_ci_runs_the_readme_test_command() -> None:
    quick_start = _blocks("bash")[0].strip().splitlines()
    test_command = quick_start[1].strip()
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert test_command in [line.strip() for line in ci]


def test_api_tour_runs_and_is_right() -> None:
    scope: dict[str, object] = {}
    exec(compile(_blocks("python")[0], "README.md", "exec"), scope)
    free = scope["free"]
    ctrl = scope["ctrl"]
    np.testing.assert_allclose(free.x, [[1.0, 0.0]], atol=1e-9)  # type: ignore[attr-defined]
    np.testing.assert_allclose(ctrl.x, [[0.5, 0.0]], atol=1e-12)  # type: ignore[attr-defined]


def test_every_other_python_example_runs() -> None:
    for block in _blocks("python")[1:]:
        exec(compile(block, "README.md", "exec"), {})


def test_envs_and_trainers_use_only_sims_public_api() -> None:
    """particle_env and train import nothing of sim.kernels (ruff's TID251 rule says the same)
    and touch no private attribute of a BatchSystem (``batch._status`` and the like)."""
    import ast

    for folder in ("particle_env", "train"):
        for path in sorted((ROOT / folder).glob("*.py")):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.module:
                    names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
                bad = [n for n in names if n == "sim.kernels" or n.startswith("sim.kernels.")]
                assert not bad, f"{path.name}:{node.lineno} imports {bad}"
                if isinstance(node, ast.Attribute) and node.attr.startswith("_"):
                    owner = node.value
                    name = owner.attr if isinstance(owner, ast.Attribute) else getattr(
                        owner, "id", "")
                    assert name not in ("batch", "_batch"), (
                        f"{path.name}:{node.lineno} reads {name}.{node.attr}, private to sim")
