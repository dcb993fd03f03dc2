"""``dexrl models list`` and ``dexrl models export``."""

from __future__ import annotations

import argparse
from pathlib import Path

import mujoco

from dexrl.models import hands, scenes


def _row(name: str) -> list[str]:
    try:
        h = hands.get(name)
    except FileNotFoundError as e:  # a Menagerie hand whose files are missing
        why = "set MENAGERIE_ROOT" if "MENAGERIE_ROOT is unset" in str(e) else str(e)[:60]
        return [name, "menagerie", "-", "-", f"(model not found: {why})"]
    per = ", ".join(f"{f} {n}" for f, n in h.doa_per_finger.items())
    return [name, h.source, str(h.dof), str(h.doa), per]


def list_hands() -> str:
    rows = [["name", "source", "joints", "DoA", "DoA per finger"]]
    rows += [_row(n) for n in hands.names()]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def export(hand: str, task: str, out: str | Path) -> Path:
    """Write the compiled scene of ``task`` for ``hand`` as MJCF that MjModel loads."""
    from dexrl import registry  # the CLI reads the task registry; the models layer does not

    entry = registry.get(task)  # unknown tasks refused, listing the valid ones
    spec = registry.load(entry.task).scene(hands.get(hand), registry.preset(task, "paper"))
    scenes.compile_scene(spec)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(spec.to_xml())
    mujoco.MjModel.from_xml_path(str(out))  # what we promise: it loads
    return out


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="dexrl models", description="List and export hand models.")
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("list", help="print the registered hands")
    e = sub.add_parser("export", help="write a task scene as MJCF")
    e.add_argument("--hand", required=True)
    e.add_argument("--task", default="reorient", help="a registered task (dexrl train --help)")
    e.add_argument("out", help="output .xml path")
    ns = p.parse_args(argv)
    if ns.cmd == "list":
        print(list_hands())
        return 0
    try:
        path = export(ns.hand, ns.task, ns.out)
    except (KeyError, FileNotFoundError) as err:
        raise SystemExit(f"dexrl models export: {err}") from err
    print(f"wrote {path}")
    return 0
