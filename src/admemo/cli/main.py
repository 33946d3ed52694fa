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
    "train": {
        "sft": "admemo.training.sft:SFTConfig",
        "rl": "admemo.training.rl.trainer:RLConfig",
    },
    "eval": "admemo.eval.evaluate:EvalConfig",
    "reproduce": "admemo.eval.reproduce:ReproduceConfig",
    "plot-training": "admemo.viz.curves:PlotTrainingCmd",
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
    name, rest = argv[0], argv[1:]
    cls = _load(table[name])
    default = None
    if hasattr(cls, "presets") and "--preset" in rest and not hasattr(cls, "preset"):
        i = rest.index("--preset")
        presets = cls.presets()
        if i + 1 >= len(rest) or rest[i + 1] not in presets:
            print(f"--preset takes one of {sorted(presets)}")
            return 2
        default, rest = presets[rest[i + 1]], rest[:i] + rest[i + 2:]
    cfg = tyro.cli(cls, args=rest, prog=f"{prog} {name}", default=default)
    cfg.run()
    return 0


if __name__ == "__main__":
    sys.exit(main())
