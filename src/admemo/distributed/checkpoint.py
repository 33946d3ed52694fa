"""Sharded checkpoints with ``torch.distributed.checkpoint`` (DCP): save on N ranks, resume on M, consolidate.

Layout of ``RUN/checkpoint`` in the sharded format (the same directory swap and completion marker as the full
format, :func:`admemo.training.common.save_checkpoint`; both from :mod:`admemo.checkpoints`)::

    checkpoint/
      dcp/                       DCP files: {"model": ..., "optim": ...} by parameter name (every rank writes its shards)
      skeleton/                  the model's config, tokenizer and admemo files, no weights (rank 0)
      trainer_state.json/.safetensors   scheduler, step, RNG, extra (rank 0)
      sharded.json               {"format": "dcp", "lora": {...} | null, "world": N}
      checkpoint_complete.json   written last

State dicts come from ``torch.distributed.checkpoint.state_dict.get_state_dict`` (parameter-name keys, the same
for an FSDP2-sharded, a DDP or a plain model), so a checkpoint written by 2 FSDP ranks loads into 1 plain process
and the reverse: DCP reshards on load. :func:`consolidate` builds the model from ``skeleton/``, loads ``dcp/`` and
writes a ``from_pretrained`` directory (LoRA merged).
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path


from admemo.distributed.env import DistEnv, barrier
from admemo.errors import AdmemoError

SHARDED_FILE = "sharded.json"


def is_sharded(ckpt: Path) -> bool:
    return (Path(ckpt) / SHARDED_FILE).is_file()


def _dcp():
    import torch.distributed.checkpoint as dcp
    from torch.distributed.checkpoint.state_dict import get_state_dict, set_state_dict
    return dcp, get_state_dict, set_state_dict


# -- the model without its weights ------------------------------------------------------------
def save_skeleton(model, path: Path) -> None:
    """Config, tokenizer and admemo files of ``model`` (no weights): enough to build it again with any weights."""
    from admemo.models.registry import write_admemo_files
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    if model.backend == "tiny":
        model.config.save_pretrained(path)
        model.codec.save(str(path / "tokenizer.json"))
    elif model.backend == "hf":
        from dataclasses import asdict
        base = model.base_model()
        base.config.save_pretrained(path)
        model.tokenizer.save_pretrained(path)
        model.image_processor.save_pretrained(path)
        (path / "admemo_hf.json").write_text(json.dumps(asdict(model.config), indent=2))
    else:
        raise AdmemoError(f"sharded checkpoints: backend {model.backend!r} has no skeleton (known: tiny, hf)")
    write_admemo_files(model, path)


def load_skeleton(path: Path):
    """The policy a skeleton describes, with freshly initialised weights (to be overwritten)."""
    from admemo.models.registry import attach_meta, backend_of
    path = Path(path)
    name = backend_of(path)
    if name == "tiny":
        from admemo.models.tiny.configuration_tiny import TinyVLAConfig
        from admemo.models.tiny.modeling_tiny import TinyVLA
        from admemo.models.tiny.tokenizer import TextCodec
        cfg = TinyVLAConfig.from_pretrained(path)
        model = TinyVLA(cfg, TextCodec.load(str(path / "tokenizer.json"), cfg.n_bins))
    elif name == "hf":
        from admemo.models.hf.modeling_hf import HFVLA
        model = HFVLA.from_config_dir(path)
    else:
        raise AdmemoError(f"{path}: backend {name!r} has no skeleton loader (known: tiny, hf)")
    return attach_meta(model, path)


# -- save / load ------------------------------------------------------------------------------
def save_sharded(run_dir: Path, model, optimizer, scheduler, step: int, extra: dict, env: DistEnv,
                 lora: dict | None = None) -> Path:
    """Write ``run_dir/checkpoint`` in the sharded format (collective: every rank calls it)."""
    from admemo.atomic import write_json
    from admemo.checkpoints import CHECKPOINT_MARKER, _promote, _remove_dir, rng_state, save_trainer_state
    dcp, get_state_dict, _ = _dcp()
    run_dir = Path(run_dir)
    tmp = run_dir / "checkpoint.tmp"
    if env.main:
        _promote(run_dir)  # settle a swap a kill interrupted
        _remove_dir(tmp)
        tmp.mkdir(parents=True)
    barrier(env)
    msd, osd = get_state_dict(model, optimizer)
    dcp.save({"model": msd, "optim": osd}, checkpoint_id=str(tmp / "dcp"))
    barrier(env)
    if env.main:
        save_skeleton(model, tmp / "skeleton")
        save_trainer_state(tmp, {"scheduler": scheduler.state_dict() if scheduler else None, "step": step,
                                 "rng": rng_state(), "extra": extra})
        write_json(tmp / SHARDED_FILE, {"format": "dcp", "lora": lora, "world": env.world})
        write_json(tmp / CHECKPOINT_MARKER, {"step": int(step)})
        _promote(run_dir)
    barrier(env)
    return run_dir / "checkpoint"


def load_sharded(ckpt: Path, model, optimizer=None) -> None:
    """Load a sharded checkpoint's model (and optimizer) state into ``model`` as wrapped now (any world size)."""
    dcp, get_state_dict, set_state_dict = _dcp()
    ckpt = Path(ckpt)
    if optimizer is None:
        from torch.distributed.checkpoint.state_dict import get_model_state_dict, set_model_state_dict
        msd = get_model_state_dict(model)
        dcp.load({"model": msd}, checkpoint_id=str(ckpt / "dcp"))
        set_model_state_dict(model, msd)
        return
    msd, osd = get_state_dict(model, optimizer)
    dcp.load({"model": msd, "optim": osd}, checkpoint_id=str(ckpt / "dcp"))
    set_state_dict(model, optimizer, model_state_dict=msd, optim_state_dict=osd)


def restore(ckpt: Path, model, optimizer, sharded: bool, scheduler=None) -> int:
    """Resume a trainer from ``ckpt``: the optimizer state (from the DCP shards when ``sharded``, which also load
    the model, else from the full checkpoint's trainer state), the scheduler when given, and the RNG state; returns
    the step to continue from. The one resume path of ``train_sft`` and ``train_rl``."""
    from admemo.checkpoints import load_trainer_state, set_rng_state
    st = load_trainer_state(ckpt)
    if sharded:
        load_sharded(ckpt, model, optimizer)
    else:
        optimizer.load_state_dict(st["optimizer"])
    if scheduler is not None:
        scheduler.load_state_dict(st["scheduler"])
    set_rng_state(st["rng"])
    return st["step"]


def sharded_meta(ckpt: Path) -> dict:
    return json.loads((Path(ckpt) / SHARDED_FILE).read_text())


def consolidate(ckpt: Path, out: Path) -> Path:
    """A ``from_pretrained`` model directory from a sharded checkpoint (one process; LoRA adapters merged)."""
    ckpt, out = Path(ckpt), Path(out)
    if not is_sharded(ckpt):
        raise AdmemoError(f"{ckpt}: not a sharded checkpoint (no {SHARDED_FILE})")
    model = load_skeleton(ckpt / "skeleton")
    lora = sharded_meta(ckpt).get("lora")
    if lora:
        from admemo.models.hf.lora import apply_lora
        apply_lora(model, **lora)
    load_sharded(ckpt, model)
    tmp = out.with_name(out.name + ".tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    model.save_pretrained(tmp)
    shutil.rmtree(out, ignore_errors=True)
    tmp.rename(out)
    return out


def main(argv: list[str] | None = None) -> int:
    """``python -m admemo.distributed.checkpoint RUN/checkpoint OUT``: consolidate a sharded checkpoint."""
    import sys
    args = list(sys.argv[1:] if argv is None else argv)
    if len(args) != 2:
        print("usage: python -m admemo.distributed.checkpoint CHECKPOINT_DIR OUT_MODEL_DIR", file=sys.stderr)
        return 2
    print(consolidate(Path(args[0]), Path(args[1])))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
