"""Entry point: ``admemo [--version] [--debug] <command> [<subcommand>] [--options]``.

Commands are config dataclasses with a ``run()`` method, parsed by tyro. Groups (``data``,
``train``) hold subcommands. ``admemo --help`` lists every command with the first line of its
config's docstring (read from the source, so the listing does not import torch).

Options every leaf command understands besides its own fields:

- ``--preset NAME`` (commands whose config has ``presets()``): the named config object gives the
  defaults; ``admemo train sft --preset tiny --help`` shows the preset's values as the defaults.
- ``--config PATH``: a run config saved as typed JSON (``sft_config.json``, ``rl_config.json``,
  ``eval_config.json``, ...) gives the defaults (it wins over ``--preset``); flags still override.
- ``--debug`` (anywhere, or ``ADMEMO_DEBUG=1``): full tracebacks and debug logging.

Errors: an :class:`~admemo.errors.AdmemoError` (bad input, bad flag value) prints
``error: <message>`` on one line to stderr and exits 2, with no traceback; tyro's usage errors also
exit 2; an OSError naming its file (disk full, permission denied) prints ``error: <file>: <reason>`` and exits 2;
any other exception is a bug: one line naming it and how to get the traceback, exit 1. A
:class:`~admemo.checks.ConfigValueError` of the command's own config (``SFTConfig.window must be >= 1``) is
printed with the flag's name (``--window must be >= 1, got 0``; a nested config's as ``--world.cruise-mps``; a config
block's fields, :mod:`admemo.blocks`, are unprefixed: ``Optim.lr must be > 0`` is ``--lr must be > 0``).
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import importlib.util
import sys
from pathlib import Path
from typing import Annotated, Literal, Optional

# name -> "module:Class" (lazy imports keep `admemo --help` fast)
COMMANDS: dict[str, str | dict[str, str]] = {
    "metrics": "admemo.cli.metrics_cmd:MetricsCmd",
    "data": {
        "allway": "admemo.data.allway:BuildConfig",
        "general": "admemo.data.general:GeneralBuildConfig",
        "stats": "admemo.data.stats:StatsCmd",
        "list": "admemo.data.stats:ListCmd",
        "show": "admemo.data.stats:ShowCmd",
        "pai": "admemo.data.pai.build:PaiConfig",
    },
    "train": {
        "sft": "admemo.training.sft:SFTConfig",
        "rl": "admemo.training.rl.trainer:RLConfig",
        "text": "admemo.training.pretrain:PretrainConfig",
    },
    "eval": "admemo.eval.evaluate:EvalConfig",
    "eval-closed-loop": "admemo.closedloop.evaluate:ClosedLoopConfig",
    "reproduce": "admemo.reproduce.command:ReproduceConfig",
    "plot-training": "admemo.viz.curves:PlotTrainingCmd",
    "viz": "admemo.viz.episode:VizCmd",
    "memory": {"write": "admemo.portability.writer:MemoryWriteCmd", "bench": "admemo.portability.bench:BenchCmd"},
    "portability": "admemo.portability.experiment:PortabilityConfig",
}
GROUP_HELP = {"data": "Build, inspect and picture datasets.", "train": "Train a model: SFT (eq. 2) or Da Capo RL."}
GROUP_HELP["memory"] = "Plug-and-play memory: write AD-Memo memory for any frames; answer and score benchmarks with it."
DEBUG_HINT = "rerun with --debug (or ADMEMO_DEBUG=1) for the traceback"


def _load(spec: str):
    mod, cls = spec.split(":")
    return getattr(importlib.import_module(mod), cls)


def _first_doc_line(spec: str) -> str:
    """First line of the class docstring, read from the module's source without importing it."""
    mod, cls = spec.split(":")
    try:
        origin = importlib.util.find_spec(mod).origin
        tree = ast.parse(Path(origin).read_text())
    except (AttributeError, ImportError, OSError, SyntaxError):
        return ""
    for node in tree.body:
        if isinstance(node, ast.ClassDef) and node.name == cls:
            doc = ast.get_docstring(node) or ""
            line = doc.strip().splitlines()[0] if doc.strip() else ""
            if line.startswith("``admemo") and ": " in line:  # "``admemo eval``: evaluate ..." -> "Evaluate ..."
                line = line.split(": ", 1)[1]
                line = line[:1].upper() + line[1:]
            return line
    return ""


def _usage(prog: str, table: dict) -> str:
    width = max(len(k) for k in table) + 2
    rows = []
    for k, v in table.items():
        desc = GROUP_HELP.get(k, "") if isinstance(v, dict) else _first_doc_line(v)
        sub = f" ({', '.join(v)})" if isinstance(v, dict) else ""
        rows.append(f"  {k.ljust(width)}{desc}{sub}")
    top = prog == "admemo"
    head = f"usage: {prog} {'[--version] [--debug] ' if top else ''}{{{','.join(table)}}} ..."
    tail = (f"\nRun '{prog} <command> --help' for a command's options. Global flags: --version, "
            "--debug (full tracebacks; or ADMEMO_DEBUG=1).") if top else f"\nRun '{prog} <command> --help' for its options."
    return head + "\n\ncommands:\n" + "\n".join(rows) + "\n" + tail


def _close_progress_bars() -> None:
    """End the progress bars a failed command left open, so the error starts its own line."""
    tqdm = sys.modules.get("tqdm")
    for bar in list(getattr(getattr(tqdm, "tqdm", None), "_instances", None) or []):
        try:
            bar.close()
        except Exception:  # noqa: BLE001 - a bar that cannot close must not hide the error
            pass


def _one_line(e: BaseException) -> str:
    return " ".join(str(e).split()) or type(e).__name__


def _take_option(args: list[str], name: str) -> str | None:
    """The value of ``--name VALUE`` / ``--name=VALUE`` in args (the last one wins), left in place."""
    val = None
    for i, a in enumerate(args):
        if a == name and i + 1 < len(args):
            val = args[i + 1]
        elif a.startswith(name + "="):
            val = a.split("=", 1)[1]
    return val


def _bare_option(args: list[str], name: str, value: str) -> list[str]:
    """``--name`` given without a value (last, or followed by another ``--flag``) gets ``value``: an option whose
    value is optional (``--ray [ADDRESS]``)."""
    out = []
    for i, a in enumerate(args):
        out.append(a)
        if a == name and (i + 1 == len(args) or args[i + 1].startswith("--")):
            out.append(value)
    return out


def _preset_description(cls, presets: dict) -> str:
    """One line per preset: its values that differ from the config's plain defaults (by flag name)."""
    from admemo.blocks import leaves
    base = presets.get("paper")
    lines = []
    for name, p in presets.items():
        if base is None or p is base:
            lines.append(f"  {name}: the defaults below when no --preset is given" if p is base else f"  {name}")
            continue
        mine, theirs = leaves(p), leaves(base)
        diff = ", ".join(f"{k}={v!r}" for k, v in mine.items() if v != theirs[k])
        lines.append(f"  {name}: {diff}")
    return "Presets (--preset NAME; '--preset NAME --help' shows its values as the defaults):\n" + "\n".join(lines)


def _parse(cls, rest: list[str], prog: str):
    import tyro

    from admemo.configfile import load_config
    from admemo.errors import AdmemoError

    if "ray" in {f.name for f in dataclasses.fields(cls)}:
        rest = _bare_option(rest, "--ray", "default")
    presets = cls.presets() if hasattr(cls, "presets") else {}
    preset, config = (_take_option(rest, "--preset") if presets else None), _take_option(rest, "--config")
    if preset is not None and preset not in presets:
        raise AdmemoError(f"--preset {preset!r}: not one of {sorted(presets)}")
    default = presets[preset] if preset else None
    if config is not None:
        default = load_config(cls, Path(config))
    doc = (cls.__doc__ or "").strip().replace("``", "")
    desc = doc + ("\n\n" + _preset_description(cls, presets) if presets else "")
    if hasattr(cls, "help_epilog"):
        desc += "\n\n" + cls.help_epilog()
    fields = [("cfg", Annotated[cls, tyro.conf.arg(name="")])]
    if presets:
        fields.append(("preset", Annotated[Optional[Literal[tuple(presets)]], tyro.conf.arg(  # noqa: UP007
            help=f"Named defaults ({', '.join(presets)}); see the list above.")], dataclasses.field(default=None)))
    fields.append(("config", Annotated[Optional[Path], tyro.conf.arg(  # noqa: UP007
        help="Reload a saved run config (typed JSON, e.g. RUN/sft_config.json) as the defaults; flags override it.")],
        dataclasses.field(default=None)))
    wrapper = dataclasses.make_dataclass(f"{cls.__name__}Command", fields)
    wdefault = None
    if default is not None:
        wdefault = wrapper(cfg=default, **({"preset": preset} if presets else {}), config=None if config is None else Path(config))
    return tyro.cli(wrapper, args=rest, prog=prog, description=desc, default=wdefault).cfg


def _dispatch(argv: list[str]) -> int:
    table, prog = COMMANDS, "admemo"
    while argv and argv[0] in table and isinstance(table[argv[0]], dict):
        prog, table, argv = f"{prog} {argv[0]}", table[argv[0]], argv[1:]
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in table:
        ok = bool(argv) and argv[0] in ("-h", "--help")
        if argv and not ok:
            print(f"error: unknown command {argv[0]!r} for {prog}", file=sys.stderr)
        print(_usage(prog, table), file=sys.stdout if ok else sys.stderr)
        return 0 if ok else 2
    name, rest = argv[0], argv[1:]
    from admemo.checks import ConfigValueError
    from admemo.errors import AdmemoError
    cls = _load(table[name])
    try:
        cfg = _parse(cls, rest, f"{prog} {name}")
        cfg.run()
    except ConfigValueError as e:
        prefix = _field_prefix(cls, e.owner)
        if prefix is None:  # a config the command builds itself (e.g. reproduce's SFT runs): the library's words
            raise
        raise AdmemoError(e.for_flags(prefix)) from e
    return 0


def _field_prefix(cls, owner: str, seen: tuple = ()) -> str | None:
    """The flag prefix of the config class named ``owner`` inside command config ``cls`` ("" for ``cls``
    itself, "world." for its field ``world``, "" for a config block: its fields are unprefixed flags), or None if
    ``cls`` does not hold one."""
    import typing

    from admemo.blocks import Block
    if cls.__name__ == owner:
        return ""
    if not dataclasses.is_dataclass(cls) or cls in seen:
        return None
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # noqa: BLE001 - an unresolvable annotation: no nested flags to map
        return None
    for f in dataclasses.fields(cls):
        t = hints.get(f.name)
        if isinstance(t, type) and dataclasses.is_dataclass(t):
            sub = _field_prefix(t, owner, seen + (cls,))
            if sub is not None:
                return sub if issubclass(t, Block) else f"{f.name}.{sub}"
    return None


def main(argv: list[str] | None = None) -> int:
    import traceback

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--version"]:
        from admemo.version import __version__
        print(f"admemo {__version__}")
        return 0
    debug_flag = "--debug" in argv
    argv = [a for a in argv if a != "--debug"]
    from admemo.errors import AdmemoError
    from admemo.logs import debug_requested, setup_logging
    debug = debug_requested(debug_flag)
    import logging
    log = logging.getLogger("admemo")
    saved = (list(log.handlers), log.level, log.propagate)  # main() called from Python leaves logging as it was
    setup_logging(debug)
    try:
        return _dispatch(argv)
    except AdmemoError as e:
        _close_progress_bars()
        if debug:
            traceback.print_exc()
        print(f"error: {_one_line(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # `admemo ... | head`: the reader left; nothing more to say
        import os
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as e:  # a bug, not bad input: say so in one line unless asked for the traceback
        _close_progress_bars()
        if isinstance(e, OSError) and e.filename is not None:  # the OS refused a named file (disk full, permissions)
            if debug:
                traceback.print_exc()
            print(f"error: {e.filename}: {e.strerror or _one_line(e)}", file=sys.stderr)
            return 2
        if debug:
            traceback.print_exc()
        print(f"error: unexpected {type(e).__name__}: {_one_line(e)} ({DEBUG_HINT})", file=sys.stderr)
        return 1
    finally:
        log.handlers[:], log.propagate = saved[0], saved[2]
        log.setLevel(saved[1])


if __name__ == "__main__":
    sys.exit(main())
