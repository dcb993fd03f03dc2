"""``dexrl objects list`` and ``dexrl objects export`` (docs/objects.md)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dexrl.models import objects

FORMATS = ("stl", "obj")


def _row(shape: objects.ObjectShape) -> list[str]:
    extent = "x".join(f"{100 * e:.1f}" for e in shape.extent)
    return [
        shape.name,
        shape.kind,
        shape.split,
        str(len(shape.parts)),
        extent,
        f"{1000 * shape.mass:.0f}",
        f"{shape.friction:.2f}",
        f"{shape.symmetry:.4f}",
    ]


def list_objects(split: str = "all", seed: int = 0, n_train: int = 60, n_held_out: int = 20) -> str:
    """The table that ``dexrl objects list`` prints."""
    shapes = objects.objects(split, seed, n_train, n_held_out)
    rows = [["name", "kind", "split", "parts", "extent cm", "mass g", "friction", "symmetry"]]
    rows += [_row(s) for s in shapes]
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.append(
        f"{len(shapes)} shapes (seed {seed}); symmetry: symmetry_score, train and held-out "
        f"shapes score >= {objects.SYMMETRY_THRESHOLD}"
    )
    return "\n".join(lines)


def _summary(shape: objects.ObjectShape, file: str) -> dict:
    return {
        "name": shape.name,
        "kind": shape.kind,
        "split": shape.split,
        "file": file,
        "parts": len(shape.parts),
        "extent_m": [round(float(e), 6) for e in shape.extent],
        "radius_m": round(shape.radius, 6),
        "volume_m3": float(shape.volume),
        "mass_kg": round(shape.mass, 6),
        "friction": round(shape.friction, 4),
        "symmetric": shape.symmetric,
        "symmetry_score": round(shape.symmetry, 6),
    }


def export(
    out_dir: str | Path,
    name: str | None = None,
    split: str | None = None,
    fmt: str = "stl",
    seed: int = 0,
    n_train: int = 60,
    n_held_out: int = 20,
) -> Path:
    """Write one shape (name) or a split's shapes as mesh files and ``objects.json`` in
    out_dir; return the path of objects.json."""
    if fmt not in FORMATS:
        raise ValueError(f"unknown mesh format {fmt!r}; allowed: {', '.join(FORMATS)}")
    if (name is None) == (split is None):
        raise ValueError("give either an object name or --split, not both or neither")
    if name is not None:
        shapes = (objects.get(name, seed, n_train, n_held_out),)
    else:
        shapes = objects.objects(split, seed, n_train, n_held_out)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    entries = []
    for shape in shapes:
        file = f"{shape.name}.{fmt}"
        objects.export(shape, out / file)
        entries.append(_summary(shape, file))
    summary = {
        "seed": seed,
        "n_train": n_train,
        "n_held_out": n_held_out,
        "format": fmt,
        "symmetry_threshold": objects.SYMMETRY_THRESHOLD,
        "objects": entries,
    }
    path = out / "objects.json"
    path.write_text(json.dumps(summary, indent=2) + "\n")
    return path


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="dexrl objects", description="List and export the procedural object set."
    )
    sub = p.add_subparsers(dest="cmd", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--seed", type=int, default=0, help="the object set's seed (default 0)")
    common.add_argument("--n-train", type=int, default=60, help="train shapes (default 60)")
    common.add_argument("--n-held-out", type=int, default=20, help="held-out shapes (default 20)")
    ls = sub.add_parser("list", parents=[common], help="print the shapes of a split")
    ls.add_argument("--split", default="all", help=f"one of {', '.join(objects.SPLITS)}")
    ex = sub.add_parser(
        "export",
        parents=[common],
        help="write mesh files and objects.json",
        usage="dexrl objects export (NAME | --split SPLIT) OUT_DIR [--format stl|obj]",
    )
    ex.add_argument("target", nargs="+", metavar="NAME OUT_DIR", help="[NAME] OUT_DIR")
    ex.add_argument("--split", default=None, help=f"one of {', '.join(objects.SPLITS)}")
    ex.add_argument("--format", default="stl", help=f"one of {', '.join(FORMATS)} (default stl)")
    return p


def main(argv: list[str]) -> int:
    parser = _parser()
    try:
        ns = parser.parse_args(argv)
    except SystemExit as e:  # argparse has printed the usage and the error on stderr
        return 0 if e.code in (0, None) else 2
    try:
        if ns.cmd == "list":
            print(list_objects(ns.split, ns.seed, ns.n_train, ns.n_held_out))
            return 0
        want = 1 if ns.split is not None else 2
        if len(ns.target) != want:
            raise ValueError(
                "export takes NAME OUT_DIR, or --split SPLIT OUT_DIR; got "
                + " ".join(ns.target)
                + (f" with --split {ns.split}" if ns.split is not None else "")
            )
        name = None if ns.split is not None else ns.target[0]
        path = export(ns.target[-1], name, ns.split, ns.format, ns.seed, ns.n_train, ns.n_held_out)
    except (KeyError, ValueError) as err:
        message = err.args[0] if isinstance(err, KeyError) and err.args else err
        print(f"dexrl objects {ns.cmd}: {message}", file=sys.stderr)
        return 2
    count = len(json.loads(path.read_text())["objects"])
    print(f"wrote {count} mesh file(s) and {path}")
    return 0
