"""Every stage the real presets would run, and the config each stage builds, written as JSON without training.

    python benchmarks/reproduce_stage_configs.py STAGES.json SCRATCH_DIR

For quick, standard, seeds and full (both worlds; standard with ``--vqa-lams 1.0``): the stage graph (names,
dependencies, order) and, per stage, the arguments it passes to train_sft / train_rl / evaluate / pretrain_text /
the data builds / the learnability, portability and closed-loop runs (each replaced by a recorder that stops the
stage). Paths under SCRATCH_DIR read ``OUT``. Runs on the code before the move to ``admemo.reproduce`` too
(``PYTHONPATH=<checkout>/src``), so two outputs can be compared for equality.

Configs are recorded resolved and flattened to their leaf field names: the fields of a config block
(:mod:`admemo.blocks`: ``optim``, ``sampling``, ``io``, ...) stand beside the config's own fields, and a field
renamed when it moved into a block is written under its new name (``RENAMED``), so a record made before the
blocks and one made after compare equal when the values are the same.
"""
import dataclasses, json, sys
from pathlib import Path

out_json, root = Path(sys.argv[1]), Path(sys.argv[2])
try:
    import admemo.reproduce.allway as A
    import admemo.reproduce.general as G
    from admemo.reproduce import ReproduceConfig
    NEW = True
except ImportError:
    import admemo.eval.reproduce as A
    import admemo.eval.reproduce_general as G
    from admemo.eval.reproduce import ReproduceConfig
    NEW = False
import admemo.training.pretrain as PT
import admemo.closedloop.evaluate as CL
import admemo.data.general as DG
import admemo.models.loading as ML
from admemo.training.learnability import LearnabilityConfig
from admemo.portability.experiment import PortabilityConfig


try:
    from admemo.blocks import Block
except ImportError:  # the code before the config blocks
    Block = ()
RENAMED = {"SFTConfig": {"lr_lm": "lr"}}
"""Config fields that a block holds under another name: old name -> new name, per config class."""


def leaves(o) -> dict:
    """A config's fields, a block's fields in place of the block."""
    d = {}
    for f in dataclasses.fields(o):
        v = getattr(o, f.name)
        if isinstance(v, Block) if Block else False:
            d.update(leaves(v))
        else:
            d[RENAMED.get(type(o).__name__, {}).get(f.name, f.name)] = v
    return d


class Skip(Exception):
    pass


REC: list = []
CUR = [None]


def norm(o):
    if dataclasses.is_dataclass(o) and not isinstance(o, type):
        o = leaves(o)
    if isinstance(o, dict):
        return {str(k): norm(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [norm(v) for v in o]
    if isinstance(o, Path):
        return str(o).replace(str(root), "OUT")
    if isinstance(o, (int, float, str, bool)) or o is None:
        return o
    return repr(o)


def rec(kind):
    def f(*args, **kw):
        REC.append({"stage": CUR[0], "kind": kind, "args": norm(list(args)), "kw": norm(kw)})
        raise Skip()
    return f


def method(kind):
    def f(self, *a, **kw):
        REC.append({"stage": CUR[0], "kind": kind, "args": norm([self])})
        raise Skip()
    return f


for mod in (A, G):
    for name in ("train_sft", "train_rl", "evaluate"):
        if hasattr(mod, name):
            setattr(mod, name, rec(name))
A._steps_matched_sft = rec("steps_matched_sft")
PT.pretrain_text = rec("pretrain_text")
CL.closed_loop_table = rec("closed_loop_table")
DG.build = rec("general_build")
ML.load_policy = rec("load_policy")
A.build = rec("allway_build")
LearnabilityConfig.run = method("learnability")
PortabilityConfig.run = method("portability")


def call(name, fn):
    CUR[0] = name
    try:
        fn()
        REC.append({"stage": name, "kind": "returned"})
    except Skip:
        pass


def fake_run_stage(out, name, fn, times, progress=None):
    call(name, fn)


class Done(Exception):
    pass


def fake_run_stages(out, stages, workers, **kw):
    REC.append({"graph": {n: list(st[0]) for n, st in stages.items()}})
    for n, st in stages.items():
        call(n, st[1])
    raise Done()


# stage functions and splits are called through these names in both versions
for mod in (A, G):
    mod.run_stage = fake_run_stage
    mod.run_stages = fake_run_stages
G.hard_split = rec("hard_split")
G.unmerged_split = rec("unmerged_split")

result = {}
for preset in ("quick", "standard", "seeds", "full"):
    for world in (("allway", "general") if preset != "seeds" else ("allway",)):
        REC.clear()
        out = root / f"{preset}_{world}"
        (out / "stages").mkdir(parents=True, exist_ok=True)
        cfg = ReproduceConfig(out=out, preset=preset, world=world, vqa_lams=(1.0,) if preset == "standard" else ())
        try:
            if NEW:
                from admemo.reproduce.command import WORLDS
                w = WORLDS[world]
                w.stages(w.run_of(cfg))
            elif world == "allway":
                A._reproduce_allway(cfg)
            else:
                G.reproduce_general(cfg.preset, cfg.out / "general", seed=cfg.seed, workers=cfg.workers,
                                    lanes=cfg.lanes, overrides=cfg.general_overrides, skip_invalid=cfg.skip_invalid)
        except Done:
            pass
        result[f"{preset}/{world}"] = list(REC)
        print(preset, world, len(REC), "records", flush=True)
out_json.write_text(json.dumps(result, indent=1, sort_keys=True))
