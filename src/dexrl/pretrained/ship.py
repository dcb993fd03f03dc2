"""Ship a trained run as a pretrained policy inside the package.

``python -m dexrl.pretrained.ship RUN NAME [--card FILE]`` copies the run's ``run.json``,
``checkpoints/latest.pt`` and ``metrics.csv`` (when present) into ``dexrl/pretrained/NAME/``,
with ``card.md`` (``--card FILE``, else a stub from the run to be completed), after checking
that the run opens, the checkpoint is one of its task and hand, and the policy loads and acts.
Files over 5 MB are refused: the weights ship inside the package. Then ``git add`` the folder;
``pyproject.toml`` already installs every shipped policy's files.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from dexrl import pretrained

MAX_BYTES = 5 * 1024 * 1024
"""Largest file that may ship (the weights live inside the package)."""

FILES = (pretrained.RUN_JSON, pretrained.CHECKPOINT, pretrained.METRICS)
REQUIRED = (pretrained.RUN_JSON, pretrained.CHECKPOINT)


def default_card(run, run_dir: str | Path, name: str) -> str:
    """A stub card from the run's metadata and checkpoint, to be completed by hand."""
    ck = run.load_checkpoint()
    learner = run.meta.get("learner", "?")
    return (
        f"# {name}\n\n"
        f"Task `{run.task}`, hand `{run.hand}`, learner `{learner}`, seed {run.seed}, preset "
        f"`{run.meta.get('preset', '?')}`; iteration {ck.get('iteration', '?')}, "
        f"{ck.get('env_steps', 0):,} env steps. Shipped from `{Path(run_dir).name}` "
        f"(commit {run.meta.get('git_commit')}).\n\n"
        f"## Training\n\nTODO: the command line and the machine.\n\n"
        f"## Protocol figures\n\nTODO: `dexrl eval pretrained:{name}`.\n"
    )


def _check_room(root: Path, name: str) -> None:
    """Refuse a name nested inside, or containing, another shipped policy."""
    parts = name.split("/")
    for i in range(1, len(parts)):
        above = root.joinpath(*parts[:i])
        if (above / pretrained.RUN_JSON).is_file():
            raise ValueError(f"'{name}' would lie inside shipped policy '{'/'.join(parts[:i])}'")
    inside = [n for n in pretrained.names(root) if n.startswith(name + "/")]
    if inside:
        raise ValueError(f"'{name}' would contain shipped policies {inside}")


def ship(run_dir: str | Path, name: str, card_text: str | None = None, *,
         root: str | Path | None = None, overwrite: bool = False, check: bool = True) -> Path:  # fmt: skip
    """Copy run ``run_dir`` into ``ROOT/name`` (``root``: another package folder, for tests);
    returns the folder. ``card_text`` None writes :func:`default_card`. ``check`` loads the
    copy with :func:`dexrl.pretrained.load_folder` and acts once before it replaces anything
    (learners without a loader yet are copied unchecked)."""
    from dexrl.runs.lifecycle import CheckpointError, Run

    pretrained.check_name(name)
    src = Path(run_dir)
    run = Run.open(src)  # CheckpointError for a bad folder
    run.load_checkpoint()  # a dexrl checkpoint of this task and hand, or CheckpointError
    present = [f for f in FILES if (src / f).is_file()]
    missing = [f for f in REQUIRED if f not in present]
    if missing:
        raise CheckpointError(f"'{src}' lacks {missing}")
    for f in present:
        size = (src / f).stat().st_size
        if size > MAX_BYTES:
            raise ValueError(
                f"'{src / f}' is {size / 1e6:.1f} MB, over the {MAX_BYTES / 2**20:.0f} MB limit of "
                f"a shipped file (weights ship inside the package; train a smaller model)"
            )
    base = pretrained.ROOT if root is None else Path(root)
    dest = base / name
    _check_room(base, name)
    if dest.exists() and not overwrite:
        raise FileExistsError(f"'{dest}' exists; pass overwrite=True (--force) to replace it")
    text = default_card(run, src, name) if card_text is None else card_text
    dest.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", dir=dest.parent))
    stage.chmod(0o755)  # mkdtemp's 0700 would stay on the shipped folder
    try:
        for f in present:
            (stage / f).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(src / f, stage / f)
        (stage / pretrained.CARD).write_text(text if text.endswith("\n") else text + "\n")
        if check:
            _check_loads(stage, name)
        if dest.exists():
            shutil.rmtree(dest)
        stage.rename(dest)
    finally:
        if stage.exists():
            shutil.rmtree(stage)
    return dest


def _check_loads(path: Path, name: str) -> None:
    import numpy as np

    try:
        policy = pretrained.load_folder(path, name)
    except NotImplementedError as e:
        print(f"dexrl ship: not checked ({e})", file=sys.stderr)
        return
    policy.reset()
    obs = {g: np.zeros(policy.obs_dims[g], np.float32) for g in policy.obs_groups}
    action = policy.act(obs)
    if action.shape != (policy.action_dim,) or not np.all(np.isfinite(action)):
        raise ValueError(f"the policy of '{path}' gives a bad action {action}")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m dexrl.pretrained.ship",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", metavar="RUN", help="run folder (runs/TASK/NAME)")
    p.add_argument("name", metavar="NAME", help="policy name, e.g. reorient/shadow-like")
    p.add_argument("--card", default=None, metavar="FILE", help="card.md text (default: a stub)")
    p.add_argument("--root", default=None, help="package folder (default: dexrl/pretrained)")
    p.add_argument("--force", action="store_true", help="replace an existing policy")
    p.add_argument("--no-check", action="store_true", help="do not load the copy to check it")
    args = p.parse_args(argv)
    from dexrl.runs.lifecycle import CheckpointError

    try:
        card_text = Path(args.card).read_text() if args.card else None
        dest = ship(args.run, args.name, card_text, root=args.root, overwrite=args.force,
                    check=not args.no_check)  # fmt: skip
    except (CheckpointError, ValueError, FileExistsError, OSError) as e:
        print(f"dexrl ship: {e}", file=sys.stderr)
        return 2
    total = sum(f.stat().st_size for f in dest.rglob("*") if f.is_file())
    print(f"dexrl: shipped {args.run} as pretrained:{args.name} → {dest} ({total / 1e3:.0f} kB)")
    if card_text is None:
        print(f"dexrl: complete {dest / pretrained.CARD} (training, protocol figures)")
    print(f"dexrl: then `git add {dest}`")
    return 0


if __name__ == "__main__":
    sys.exit(main())
