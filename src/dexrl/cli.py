"""The ``dexrl`` command line: ``train | eval | plot | play | export`` (dispatched through the
task registry by :mod:`dexrl.verbs`), ``models``, ``objects``, ``sysid`` and ``bench``."""

from __future__ import annotations

import argparse
import sys


def _models(argv: list[str]) -> int:
    from dexrl.models import cli_models

    return cli_models.main(argv)


def _objects(argv: list[str]) -> int:
    from dexrl.models import cli_objects

    return cli_objects.main(argv)


def _sysid(argv: list[str]) -> int:
    from dexrl import sysid

    return sysid.main(argv)


def _bench(argv: list[str]) -> int:
    from dexrl import bench_cli

    return bench_cli.main(argv)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = argparse.ArgumentParser(
        prog="dexrl",
        description="Train, evaluate and compare dexterous-hand policies in MuJoCo.",
    )
    parser.add_argument(
        "command",
        choices=["train", "eval", "plot", "play", "export", "models", "objects", "sysid", "bench"],
    )
    parser.add_argument("rest", nargs=argparse.REMAINDER)
    if not argv or argv[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    ns = parser.parse_args(argv[:1])
    rest = argv[1:]
    if ns.command == "models":
        return _models(rest)
    if ns.command == "objects":
        return _objects(rest)
    if ns.command == "sysid":
        return _sysid(rest)
    if ns.command == "bench":
        return _bench(rest)
    from dexrl import verbs

    return verbs.main(ns.command, rest)


if __name__ == "__main__":
    raise SystemExit(main())
