"""Entry point: ``admemo <command> [<subcommand>] [--options]``.

Commands are config dataclasses with a ``run()`` method, parsed by tyro. Groups (``data``,
``train``) hold subcommands.
"""

from __future__ import annotations

import importlib
import sys

import tyro

# name -> "module:Class" (lazy imports keep `admemo --help` fast)
COMMANDS: dict[str, str | dict[str, str]] = {
    "metrics": "admemo.cli.metrics_cmd:MetricsCmd",
    "data": {
        "allway": "admemo.data.allway:BuildConfig",
        "stats": "admemo.data.stats:StatsCmd",
        "show": "admemo.data.stats:ShowCmd",
    },
}


def _load(spec: str):
    mod, cls = spec.split(":")
    return getattr(importlib.import_module(mod), cls)


def _usage(prog: str, table: dict) -> str:
    return f"usage: {prog} {{{','.join(table)}}} ...\n" + "\n".join(f"  {k}" for k in table)


def main(argv: list[str] | None = None):
    argv = list(sys.argv[1:] if argv is None else argv)
    table, prog = COMMANDS, "admemo"
    while argv and argv[0] in table and isinstance(table[argv[0]], dict):
        prog, table, argv = f"{prog} {argv[0]}", table[argv[0]], argv[1:]
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in table:
        print(_usage(prog, table))
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    name = argv[0]
    cfg = tyro.cli(_load(table[name]), args=argv[1:], prog=f"{prog} {name}")
    cfg.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
