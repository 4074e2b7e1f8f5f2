"""``sim.bench.timing``: interleaved rounds and paired ratios, and (slow) the env bench report."""

from __future__ import annotations

import re

import pytest

from sim.bench.timing import interleaved, paired_ratio


def test_interleaved_runs_every_timer_once_per_round_in_turn_after_a_warm_up_round() -> None:
    calls: list[str] = []

    def timer(name: str, value: float):
        def timed() -> float:
            calls.append(name)
            return value + len(calls)
        return timed

    out = interleaved({"a": timer("a", 0.0), "b": timer("b", 100.0)}, 3)
    assert calls == ["a", "b"] * 4  # the warm-up round, then three
    assert out == {"a": [3.0, 5.0, 7.0], "b": [104.0, 106.0, 108.0]}


def test_paired_ratio_is_the_median_of_round_by_round_ratios() -> None:
    # a slow round scales both measurements: the ratio of medians would be off, the paired
    # ratio is not
    assert paired_ratio([2.0, 4.0, 20.0], [1.0, 2.0, 10.0]) == 2.0
    assert paired_ratio([1.0, 3.0, 100.0], [1.0, 1.0, 1.0]) == 3.0
    with pytest.raises(ValueError):
        paired_ratio([1.0, 2.0], [1.0])


@pytest.mark.slow
def test_env_bench_quick_report_has_every_row(capsys: pytest.CaptureFixture[str]) -> None:
    from particle_env import bench

    assert bench.main(["--quick"]) == 0
    text = capsys.readouterr().out
    for n in bench.VECTOR_NS:
        row = re.search(rf"^vector ChainReach N={n}\s+([\d,]+)\s+bare sim ([\d,]+)/s, "
                        r"overhead ([+-]\d+)%$", text, flags=re.M)
        assert row, n
        assert int(row.group(1).replace(",", "")) > 0
    for env in ("ParticleReach-v0", "ChainReach-v0", "VortexNav-v0"):
        assert re.search(rf"^single {env}\s+[\d,]+", text, flags=re.M), env
    for env_id in bench.FIELD_TARGETS:
        name = env_id.split("/")[1]
        assert re.search(rf"^single {name}\s+[\d,]+", text, flags=re.M), name
        assert re.search(rf"^vector {name.removesuffix('-v0')} N=256\s+[\d,]+\s+bare sim",
                         text, flags=re.M), name
    ceiling = re.search(r"^  pool ceiling, \d+ us compute-only calls\s+(\d+\.\d\d)x\s+"
                        r"2 threads / 1; with the env's serial share \(\d+% of a step\): "
                        r"at best (\d+\.\d\d)x",
                        text, flags=re.M)
    assert ceiling, "the thread pool's ceiling row"
    assert float(ceiling.group(2)) <= float(ceiling.group(1))  # a serial share only lowers it
    assert "medians over 5 rounds" in text
