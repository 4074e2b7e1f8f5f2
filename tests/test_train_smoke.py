"""``python -m train`` and ``python -m train.evaluate`` run end to end at a few hundred steps."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, *args], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("runs")
    proc = _run("-m", "train", "--env", "ParticleReach-v0", "--algo", "ppo", "--quick",
                "--no-progress", "--seed", "3", "--out", str(out))
    assert "steps/s" in proc.stdout and "env time" in proc.stdout
    assert "scripted" in proc.stdout and "GIF:" in proc.stdout  # the final evaluation table
    (run,) = out.iterdir()
    return run


def test_train_quick_writes_a_run_folder(quick_run: Path) -> None:
    assert quick_run.name.startswith("ParticleReach-v0-ppo-3-")
    for name in ("model.zip", "vecnormalize.pkl", "config.json", "summary.json",
                 "evaluations.npz", "monitor.csv"):
        assert (quick_run / name).exists(), name
    assert any((quick_run / "tb").glob("events.out.tfevents.*"))
    summary = json.loads((quick_run / "summary.json").read_text())
    assert summary["timesteps"] >= 256
    assert 0.0 < summary["env_share"] < 1.0
    assert json.loads((quick_run / "config.json").read_text())["torch_threads"] == 1


def test_evaluate_writes_results_curve_and_gif(quick_run: Path) -> None:
    proc = _run("-m", "train.evaluate", str(quick_run), "--episodes", "4", "--gif-episodes",
                "1")
    assert "scripted" in proc.stdout and "random" in proc.stdout
    results = json.loads((quick_run / "results.json").read_text())
    assert set(results["policies"]) == {"trained", "random", "scripted"}
    for row in results["policies"].values():
        assert row["episodes"] == 4 and 0.0 <= row["success_rate"] <= 1.0
    assert (quick_run / "learning_curve.png").stat().st_size > 0
    assert (quick_run / "episodes.gif").read_bytes()[:6] == b"GIF89a"


def test_sac_quick_runs_in_process(tmp_path: Path) -> None:
    from train.__main__ import main

    assert main(["--env", "VortexNav-v0", "--algo", "sac", "--quick", "--no-progress",
                 "--eval-episodes", "0", "--out", str(tmp_path)]) == 0
    (run,) = tmp_path.iterdir()
    assert (run / "model.zip").exists() and (run / "vecnormalize.pkl").exists()
