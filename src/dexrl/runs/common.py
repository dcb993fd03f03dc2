"""Run folders shared by every trainer: metadata, atomic writes, the metrics CSV.

A run folder holds ``run.json`` (task, resolved config, seed, package version, git commit,
command line), ``metrics.csv`` (every logged metric, one row per log step), TensorBoard event
files, and checkpoints written atomically (a crash mid-write never leaves a broken file).
"""

from __future__ import annotations

import csv
import io
import json
import os
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import dexrl
from dexrl.runtime import (  # noqa: F401 - re-exported
    atomic_torch_save,
    atomic_write_bytes,
    atomic_write_text,
)

RUN_META = "run.json"
METRICS = "metrics.csv"


def git_commit() -> str | None:
    """The commit of the dexrl source tree, with ``+dirty`` for local changes, or None."""
    here = Path(__file__).resolve().parent
    try:
        rev = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5
        )
        if rev.returncode != 0:
            return None
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
        ).stdout.strip()
        return rev.stdout.strip() + ("+dirty" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def new_run_dir(root: str | os.PathLike[str], task: str, name: str | None = None) -> Path:
    """A fresh folder ``root/<task>/<name or timestamp>``; an existing name is refused."""
    stamp = name or time.strftime("%Y%m%d-%H%M%S")
    d = Path(root) / task / stamp
    if d.exists():
        raise FileExistsError(f"run folder '{d}' exists; use --resume {d} or another --name")
    d.mkdir(parents=True)
    return d


def write_run_meta(run_dir: Path, task: str, config: dict[str, Any], seed: int, **extra) -> dict:
    meta = {
        "task": task,
        "seed": int(seed),
        "config": config,
        "dexrl_version": dexrl.__version__,
        "git_commit": git_commit(),
        "python": sys.version.split()[0],
        "argv": sys.argv,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
        **extra,
    }
    atomic_write_text(run_dir / RUN_META, json.dumps(meta, indent=2, default=str))
    return meta


def read_run_meta(run_dir: str | os.PathLike[str]) -> dict:
    p = Path(run_dir) / RUN_META
    if not p.is_file():
        raise FileNotFoundError(f"'{run_dir}' is not a dexrl run folder (no {RUN_META})")
    return json.loads(p.read_text())


class MetricsCSV:
    """Every logged metric, one row per log call; columns grow as new keys appear.

    The file is rewritten atomically at each call (runs log at most a few thousand rows), so
    a killed run leaves a complete CSV; on resume the existing rows are read back first.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.rows: list[dict[str, Any]] = []
        self.keys: list[str] = []
        if self.path.is_file():
            with self.path.open(newline="") as fh:
                reader = csv.DictReader(fh)
                self.keys = list(reader.fieldnames or [])
                self.rows = [dict(r) for r in reader]

    def truncate_after(self, key: str, value: float) -> None:
        """Drop rows with ``row[key] > value`` (rows logged after the checkpoint resumed from)."""
        self.rows = [r for r in self.rows if float(r.get(key, 0) or 0) <= value]

    def log(self, row: dict[str, Any]) -> None:
        for k in row:
            if k not in self.keys:
                self.keys.append(k)
        self.rows.append({k: (float(v) if hasattr(v, "__float__") else v) for k, v in row.items()})
        out = io.StringIO()
        w = csv.DictWriter(out, fieldnames=self.keys)
        w.writeheader()
        w.writerows(self.rows)
        atomic_write_text(self.path, out.getvalue())


def read_metrics(run_dir: str | os.PathLike[str]) -> list[dict[str, float]]:
    """metrics.csv as a list of rows of floats (empty cells dropped)."""
    p = Path(run_dir) / METRICS
    if not p.is_file():
        return []
    with p.open(newline="") as fh:
        return [
            {k: float(v) for k, v in r.items() if v not in ("", None)} for r in csv.DictReader(fh)
        ]
