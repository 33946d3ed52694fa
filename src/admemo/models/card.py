"""Model cards: the ``README.md`` of every saved model directory.

The card is generated from the directory's own files, so it never disagrees with them:
``admemo_model.json`` (backend, agent format, frame sizes, training configs) and
``eval_results.json`` (one entry per ``admemo eval`` run on the model, keyed by its output
directory). ``admemo eval`` calls :func:`record_eval`, which updates ``eval_results.json`` under a
file lock (parallel evaluations of one model) and rewrites the card.
"""

from __future__ import annotations

import json
import logging
import os
from contextlib import contextmanager
from pathlib import Path

log = logging.getLogger(__name__)

EVAL_FILE = "eval_results.json"
CARD_KEYS = (("min_ade", "minADE (m)"), ("avg_ade", "Avg. ADE (m)"), ("ml_ade", "ML ADE (m)"), ("stop_sr", "Stop SR"),
             ("go_sr", "Go SR"), ("roll", "Roll"), ("mcq_acc", "MCQ acc."), ("decode_rate", "decode rate"))

_WHAT = {"tiny": "the embedded tiny VLA (a small CNN image encoder feeding visual tokens into a Llama-style decoder, "
                 "with a BPE tokenizer trained on the data's text)",
         "hf": "a Hugging Face Qwen-VL-family vision-language model with admemo's special and trajectory tokens added"}


@contextmanager
def _locked(path: Path):
    import fcntl
    with open(path / ".admemo.lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _atomic_write(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _fmt(v) -> str:
    if v is None or (isinstance(v, float) and v != v):
        return "n/a"
    return f"{v:.3f}" if isinstance(v, float) else str(v)


def render_card(path: Path) -> str:
    """The card's markdown for the model in ``path``."""
    from admemo.models.registry import read_model_meta
    path = Path(path)
    meta = read_model_meta(path)
    backend, spec = meta["backend"], meta["agent_spec"]
    stages = [h.get("stage", "?") for h in meta["train_history"]]
    lines = ["---", "library_name: admemo", f"tags: [admemo, driving, vision-language-action, {backend}]", "---", "",
             f"# admemo driving agent ({backend} backend{', ' + ' + '.join(stages) if stages else ''})", "",
             f"A vision-language-action driving agent with language memory (AD-Memo): {_WHAT.get(backend, backend)}. "
             "Given the latest camera frames, its past trajectory and its memory it writes a chain of thought, "
             "a memory entry and trajectory tokens; it also answers multiple-choice questions about the scene.", ""]
    if spec is not None:
        lines += ["## Agent format", "", "| field | value |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in spec.items()]
        if meta["frame_sizes"]:
            lines += [f"| frames (H x W px) | {', '.join(f'{c}: {h} x {w}' for c, (h, w) in meta['frame_sizes'].items())} |"]
        lines += [""]
    else:
        lines += ["This directory records no agent format (a base model): `admemo eval` needs `--memory-mode` and "
                  "`--horizon`.", ""]
    lines += ["## Load it", "", "```python", "import admemo  # registers the admemo model types with transformers",
              "from admemo.models.loading import load_policy", "",
              f'policy = load_policy("{path.name}")  # generate() / score(); policy.agent_spec is its format']
    if backend == "tiny":
        lines += ["", "from transformers import AutoConfig, AutoModel",
                  f'model = AutoModel.from_pretrained("{path.name}")  # the same TinyVLA through transformers']
    lines += ["```", "", f"Evaluate: `admemo eval --model {path.name} --data DATA_DIR` (the agent format comes from this directory).", ""]
    for h in meta["train_history"]:
        lines += [f"## Training: {h.get('stage', '?')}", "", "```json", json.dumps(h.get("config", {}), indent=2), "```", ""]
    evals = _read_evals(path)
    if evals:
        lines += ["## Evaluation (`admemo eval`, keyframes before the ground-truth stop)", "",
                  "| run | split | clips | memory mode | T | K | " + " | ".join(n for _, n in CARD_KEYS) + " |",
                  "|---" * (6 + len(CARD_KEYS)) + "|"]
        for key, e in sorted(evals.items()):
            m = e.get("metrics", {})
            lines.append(f"| {e.get('name', key)} | {e.get('split', '?')} | {e.get('clips', '?')} | {e.get('memory_mode', '?')} | "
                         f"{e.get('horizon', '?')} | {e.get('rollouts', '?')} | " + " | ".join(_fmt(m.get(k)) for k, _ in CARD_KEYS) + " |")
        lines += ["", f"Full numbers with bootstrap CIs: each run's `metrics.json` (paths in `{EVAL_FILE}`).", ""]
    return "\n".join(lines)


def _read_evals(path: Path) -> dict:
    f = path / EVAL_FILE
    if not f.exists():
        return {}
    try:
        return json.loads(f.read_text())
    except ValueError:
        log.warning("%s: unreadable, the card's evaluation section is left out", f)
        return {}


def write_model_card(path: str | Path) -> Path:
    path = Path(path)
    _atomic_write(path / "README.md", render_card(path) + "\n")
    return path / "README.md"


def record_eval(model_dir: str | Path, out_dir: str | Path, summary: dict, name: str, split: str) -> None:
    """Add (or replace) the eval run written to ``out_dir`` in the model's card. A model directory that
    cannot be written (read-only) is reported in the log, never an error: the eval's own files are written."""
    model_dir = Path(model_dir)
    entry = {"name": name, "split": split, "out": str(out_dir), **{k: summary.get(k) for k in
             ("clips", "memory_mode", "reference_kind", "horizon", "rollouts", "metrics")}}
    try:
        with _locked(model_dir):
            evals = _read_evals(model_dir)
            evals[str(Path(out_dir).resolve())] = entry
            _atomic_write(model_dir / EVAL_FILE, json.dumps(evals, indent=2))
            write_model_card(model_dir)
    except OSError as e:
        log.warning("%s: model card not updated with this evaluation (%s)", model_dir, e)
