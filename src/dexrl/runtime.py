"""Process-level helpers shared by the learners and the run lifecycle: checkpoint files and
their errors, torchrun's ranks, SIGTERM handling. Below both layers, so that a learner imports
nothing above its own."""

from __future__ import annotations

import contextlib
import io
import os
import signal
import tempfile
from pathlib import Path
from typing import Any


class CheckpointError(RuntimeError):
    """A checkpoint or run folder that cannot be used (missing, corrupt, other task or hand)."""


def distributed_info() -> tuple[int, int, int]:
    """(rank, local rank, world size) from torchrun's environment variables (1 process: 0, 0, 1)."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    return int(os.environ.get("RANK", "0")), int(os.environ.get("LOCAL_RANK", "0")), world


CKPT_FORMAT = "dexrl-checkpoint-v2"


def load_checkpoint(path, task: str | None = None, hand: str | None = None) -> dict[str, Any]:
    import torch

    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"no checkpoint at '{p}'")
    try:
        ck = torch.load(p, weights_only=True, map_location="cpu")
    except Exception as e:  # noqa: BLE001 - any unpickling failure means a bad file
        first = str(e).splitlines()[0][:200] if str(e) else ""
        raise CheckpointError(
            f"checkpoint '{p}' is corrupt or not a dexrl checkpoint ({type(e).__name__}: {first})"
        ) from e
    if not isinstance(ck, dict) or ck.get("format") != CKPT_FORMAT:
        raise CheckpointError(f"'{p}' is not a dexrl checkpoint (format {CKPT_FORMAT} expected)")
    if task is not None and ck.get("task") != task:
        raise CheckpointError(f"checkpoint '{p}' is of task '{ck.get('task')}', not '{task}'")
    if hand is not None and ck.get("hand") != hand:
        raise CheckpointError(f"checkpoint '{p}' is for hand '{ck.get('hand')}', not '{hand}'")
    return ck


class _Interrupts:
    """What :func:`sigterm_as_interrupt` yields: ``deferred()`` holds a SIGTERM back until the
    end of its block (an iteration's update, its metrics row and its checkpoint are then
    committed together, never the one without the others), then raises it."""

    def __init__(self) -> None:
        self.holding = False
        self.pending = False

    def handler(self, signum, frame) -> None:
        if self.holding:
            self.pending = True
            return
        raise KeyboardInterrupt

    @contextlib.contextmanager
    def deferred(self):
        self.holding = True
        try:
            yield
        finally:
            self.holding = False
        if self.pending:
            self.pending = False
            raise KeyboardInterrupt


@contextlib.contextmanager
def sigterm_as_interrupt():
    """SIGTERM raises KeyboardInterrupt inside the block, so that a killed run checkpoints;
    inside the yielded object's ``deferred()`` it waits for the end of that block."""
    guard = _Interrupts()
    try:
        old = signal.signal(signal.SIGTERM, guard.handler)
    except ValueError:  # not the main thread: leave signals alone
        yield guard
        return
    try:
        yield guard
    finally:
        signal.signal(signal.SIGTERM, old)


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``."""
    p = Path(path)
    fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, p)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    atomic_write_bytes(path, text.encode())


def atomic_torch_save(obj: Any, path: str | os.PathLike[str]) -> None:
    """``torch.save`` that never leaves a half-written file at ``path``."""
    import torch

    buf = io.BytesIO()
    torch.save(obj, buf)
    atomic_write_bytes(path, buf.getvalue())
