"""bench/forks.py: a fork's own iterations against as many of its source's before the fork."""

import csv
import json
import runpy
from pathlib import Path

import pytest

FORKS = runpy.run_path(str(Path(__file__).parent.parent / "bench" / "forks.py"))


def _run(path: Path, forked_from: dict | None, reached: list[float]) -> Path:
    path.mkdir(parents=True)
    meta = {"task": "visual-reorient"} | ({"forked_from": forked_from} if forked_from else {})
    (path / "run.json").write_text(json.dumps(meta))
    with (path / "metrics.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["iteration", "env_steps", "targets_reached"])
        for i, r in enumerate(reached, start=1):
            w.writerow([i, 100 * i, r])
    return path


def test_fork_against_its_source_before_the_fork(tmp_path, capsys):
    origin = {"run": "src", "iteration": 4, "env_steps": 400, "sets": ["entropy_coef=0.005"]}
    fork = _run(tmp_path / "f", origin, [0.0, 0.0, 0.2, 0.4, 0.6, 0.8])
    got, after, before = FORKS["sides"](fork)
    assert got == origin
    assert [r["iteration"] for r in after] == [5, 6]  # the fork's own
    assert [r["iteration"] for r in before] == [3, 4]  # as many of the source's, just before
    assert FORKS["main"]([str(fork), "--keys", "targets_reached"]) == 0
    out = capsys.readouterr().out
    assert "| f | entropy_coef=0.005 | 2 | 0.0–0.0 | 0.700 / 0.300 |" in out
    assert FORKS["main"]([str(fork), "--keys", "targets_reached", "--last", "1"]) == 0
    assert "0.800 / 0.400" in capsys.readouterr().out


def test_a_run_that_is_not_a_fork_is_refused(tmp_path):
    run = _run(tmp_path / "r", None, [0.1, 0.2])
    with pytest.raises(SystemExit, match="not a fork"):
        FORKS["main"]([str(run)])
