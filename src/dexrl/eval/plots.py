"""Generic plots: training curves of run folders, KDE of recorded positions (matplotlib, Agg)."""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from dexrl.runs.common import read_metrics, read_run_meta  # noqa: E402

CURVES = (
    ("reward", "mean reward per step"),
    ("final/consecutive_successes", "consecutive successes"),
    ("targets_reached", "share of targets reached"),
)


def _group_key(run_dir: str) -> str:
    """Runs whose resolved config and hand agree (seed aside) form one group."""
    try:
        meta = read_run_meta(run_dir)
    except FileNotFoundError:
        return str(run_dir)
    cfg = dict(meta.get("config", {}))
    return json.dumps({"hand": meta.get("hand"), "config": cfg}, sort_keys=True)


def _label(run_dirs: list[str]) -> str:
    meta = read_run_meta(run_dirs[0])
    task = meta.get("config", {}).get("task", {})
    lab = f"{meta.get('hand', '?')}"
    if task.get("weights", {}).get("dist", 1) == 0:
        lab += ", weights.dist=0"
    if len(run_dirs) > 1:
        return f"{lab} ({len(run_dirs)} seeds)"
    return f"{lab} ({Path(run_dirs[0]).name})"


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    """[T] → [T] trailing moving average (the first values average what exists so far)."""
    if window <= 1 or len(y) < 2:
        return y
    c = np.cumsum(np.insert(y, 0, 0.0))
    idx = np.arange(1, len(y) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def training_curves(
    run_dirs: list[str], out_dir: Path, window: int | None = None, curves=None
) -> list[Path]:
    """One PNG per metric vs env steps; runs overlaid, same-config runs as mean ± std band.
    ``curves``: (metrics.csv column, axis label) pairs, by default reorientation's CURVES.

    Curves are smoothed by a moving average over ``window`` logged iterations (default: 1/40
    of the run, so per-iteration jitter, e.g. envs timing out together, does not hide trends).
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    groups: dict[str, list[str]] = {}
    for rd in run_dirs:
        groups.setdefault(_group_key(rd), []).append(rd)
    written = []
    for key, title in curves or CURVES:
        fig, ax = plt.subplots(figsize=(6.4, 4.0))
        for runs in groups.values():
            series = []
            for rd in runs:
                rows = [r for r in read_metrics(rd) if key in r and np.isfinite(r[key])]
                if rows:
                    y = np.array([r[key] for r in rows])
                    w = window or max(1, len(y) // 40)
                    series.append((np.array([r["env_steps"] for r in rows]), smooth(y, w)))
            if not series:
                continue
            if len(series) == 1:
                ax.plot(*series[0], label=_label(runs))
                continue
            hi = min(s[0][-1] for s in series)
            lo = max(s[0][0] for s in series)
            grid = np.linspace(lo, hi, 200) if hi > lo else np.array([lo])
            ys = np.stack([np.interp(grid, x, y) for x, y in series])
            m, sd = ys.mean(0), ys.std(0)
            (line,) = ax.plot(grid, m, label=_label(runs))
            ax.fill_between(grid, m - sd, m + sd, color=line.get_color(), alpha=0.25)
        ax.set_xlabel("environment steps")
        ax.set_ylabel(title)
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend(fontsize=8)
        fig.tight_layout()
        path = out_dir / f"curve_{key.replace('/', '_')}.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        written.append(path)
    return written


_AXES = ("X (transverse)", "Y (longitudinal)", "Z (height)")


def _kde_panels(axes, pos: np.ndarray, label: str | None, lim) -> None:
    """One KDE curve per axis of ``pos`` [P, 3] over the grid limits ``lim`` [(lo, hi)] * 3."""
    rng = np.random.default_rng(0)
    if len(pos) > 20000:  # KDE cost grows with points × grid; a sample is plenty
        pos = pos[rng.choice(len(pos), 20000, replace=False)]
    from scipy.stats import gaussian_kde

    for i, ax in enumerate(axes):
        x = pos[:, i].astype(np.float64)
        if len(x) > 1 and np.std(x) > 0:
            g = np.linspace(*lim[i], 300)
            kde = gaussian_kde(x)
            (line,) = ax.plot(g, kde(g), label=label)
            ax.fill_between(g, kde(g), alpha=0.2, color=line.get_color())


def _limits(sets: list[np.ndarray], target: np.ndarray) -> list[tuple[float, float]]:
    """Per axis: the 0.5–99.5 % range of every set and the target, 1 cm wider (a dropped
    cube's few far positions would squeeze the curves into a sliver)."""
    lim = []
    for i in range(3):
        lo = min([float(target[i])] + [float(np.percentile(p[:, i], 0.5)) for p in sets if len(p)])
        hi = max([float(target[i])] + [float(np.percentile(p[:, i], 99.5)) for p in sets if len(p)])
        lim.append((lo - 0.01, hi + 0.01))
    return lim


def _finish(fig, axes, target: np.ndarray, title: str, path: Path) -> None:
    for i, ax in enumerate(axes):
        ax.axvline(target[i], color="r", ls="--", label="target position")
        ax.set_xlabel(f"{_AXES[i]} [m]")
        ax.set_ylabel("density")
        ax.grid(alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    if title:
        fig.suptitle(title)
    if len(labels) > 1:  # below the panels, where it hides no curve
        fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=8)
        fig.tight_layout(rect=(0, 0.1, 1, 1))
    else:
        axes[0].legend(fontsize=8)
        fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def position_kde(npz: Path, out_dir: Path, title: str = "") -> list[Path]:
    """Gaussian KDE of positions [P, 3] along X (transverse), Y (longitudinal), Z (height)."""
    d = np.load(npz)
    pos, target = d["positions"], d["target_position"]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    _kde_panels(axes, pos, None, _limits([pos], target))
    path = out_dir / f"kde_{npz.stem.removeprefix('positions_')}.png"
    _finish(fig, axes, target, title, path)
    return [path]


def position_kde_compare(sets: dict[str, np.ndarray], target: np.ndarray, path: Path,
                         title: str = "") -> Path:  # fmt: skip
    """The paper's KDE figure of two or more evaluations on one set of axes: one curve per
    labelled position set [P, 3] (with and without the target position, say), and the
    target position they share."""
    target = np.asarray(target)
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8))
    lim = _limits(list(sets.values()), target)
    for label, pos in sets.items():
        _kde_panels(axes, np.asarray(pos), label, lim)
    _finish(fig, axes, target, title, path)
    return path
