"""Model cards: the ``README.md`` of every saved model directory.

The card is generated from the directory's own files, so it never disagrees with them:
``admemo_model.json`` (backend, agent format, frame sizes, training configs) and
``eval_results.json`` (one entry per ``admemo eval`` run on the model, keyed by its output
directory relative to the model's). ``admemo eval`` with its output inside the model directory (the default
``MODEL/eval-<mode>``) calls :func:`record_eval`, which updates ``eval_results.json`` under a file lock
(parallel evaluations of one model) and rewrites the card; an eval written elsewhere (``--out``) leaves the
model directory untouched.
"""

from __future__ import annotations

import json
import logging
import os
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from admemo.atomic import write_json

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


PAPER = ("Yan et al., *Vision-Language-Action Autonomous Driving Agent with Language-based Memory* (AD-Memo), "
         "ICLR 2027 submission; project page https://kaiyan289.github.io/projects/ad-memo/")
LICENSE = "apache-2.0"
"""The license of admemo's code and of the weights it trains (the package's ``pyproject.toml``); a model
fine-tuned from a third-party backbone also carries that backbone's license."""

_INTENDED = [
    "Research on driving agents that write and read language memory: open-loop evaluation (ADE / FDE, stop / go "
    "metrics, MCQ), semi-closed-loop RL (Da Capo), memory portability to other models, and the embedded "
    "simulator's closed loop.",
    "Not for driving a real vehicle, nor as a safety component of one: the model has not been validated for "
    "that, and its trajectories are predictions scored against logged human driving.",
]

_LIMITS = {
    "tiny": ["{n_params} parameters trained on procedurally rendered frames of admemo's embedded worlds: it does "
             "not transfer to real camera images.",
             "Numbers on its card are on the data it was evaluated on (the run and split named in each row); "
             "they are not comparable with the paper's PhysicalAI-AV numbers."],
    "hf": ["Inherits the backbone's knowledge, biases and license; check the base model's own card.",
           "Fine-tuned on the data named below only; scenes outside it (other cities, sensors, weather) are "
           "untested."],
}
_COMMON_LIMITS = ["Memory entries can be wrong or incomplete; a prompt's memory is text the model wrote itself, so "
                  "an early error can persist over the memory horizon.",
                  "Decode failures (an unparsable response) are reported as the decode rate; a failed memory entry "
                  "is an empty slot, a failed trajectory counts as no prediction."]


def _n_params(path: Path) -> str:
    """The parameter count of ``model.safetensors`` (from its header: no tensor is read), e.g. ``"452,736"``."""
    f = path / "model.safetensors"
    if not f.exists():
        return "An unknown number of"
    from safetensors import safe_open
    n = 0
    with safe_open(str(f), "np") as st:
        for k in st.keys():
            n += int(np.prod(st.get_slice(k).get_shape()))
    return f"{n:,}"


def _data_of(history: list[dict]) -> list[str]:
    """The data directories the training history names, oldest first (each once)."""
    seen: list[str] = []
    for h in history:
        d = (h.get("config") or {}).get("data")
        if d and str(d) not in seen:
            seen.append(str(d))
    return seen


def render_card(path: Path) -> str:
    """The card's markdown for the model in ``path``. It never names the directory itself (a checkpoint is
    written under a temporary name and renamed), so loading snippets use ``MODEL_DIR``."""
    from admemo.models.registry import read_model_meta
    path = Path(path)
    meta = read_model_meta(path)
    backend, spec = meta["backend"], meta["agent_spec"]
    stages = [h.get("stage", "?") for h in meta["train_history"]]
    lines = ["---", "library_name: admemo", f"license: {LICENSE}",
             f"tags: [admemo, driving, vision-language-action, {backend}]", "---", "",
             f"# admemo driving agent ({backend} backend{', ' + ' + '.join(stages) if stages else ''})", "",
             f"A vision-language-action driving agent with language memory (AD-Memo): {_WHAT.get(backend, backend)}. "
             "Given the latest camera frames, its past trajectory and its memory it writes a chain of thought, "
             "a memory entry and trajectory tokens; it also answers multiple-choice questions about the scene.", "",
             f"Paper: {PAPER}.", "", "## Intended use", ""]
    lines += [f"- {t}" for t in _INTENDED] + ["", "## Limitations", ""]
    lines += [f"- {t.format(n_params=_n_params(path))}" for t in _LIMITS.get(backend, []) + _COMMON_LIMITS] + ["", "## Training data", ""]
    data = _data_of(meta["train_history"])
    lines += ([f"- `{d}` (its dataset card, `README.md` there, says how it was built)" for d in data] if data else
              ["- None recorded (an untrained or base model)."]) + [""]
    if spec is not None:
        lines += ["## Agent format", "", "| field | value |", "|---|---|"]
        lines += [f"| {k} | {v} |" for k, v in spec.items()]
        if meta["frame_sizes"]:
            lines += [f"| frames (H x W px) | {', '.join(f'{c}: {h} x {w}' for c, (h, w) in meta['frame_sizes'].items())} |"]
        lines += [""]
    else:
        lines += ["This directory records no agent format (a base model): `admemo eval` needs `--memory-mode` and "
                  "`--horizon`.", ""]
    lines += ["## Load it", "", "```python", 'MODEL_DIR = "path/to/this/directory"', "",
              "import admemo  # registers the admemo model types with transformers",
              "from admemo.models.loading import load_policy", "",
              "policy = load_policy(MODEL_DIR)  # generate() / score(); policy.agent_spec is its format"]
    if backend == "tiny":
        lines += ["", "from transformers import AutoModel, AutoTokenizer",
                  "model = AutoModel.from_pretrained(MODEL_DIR)  # the same TinyVLA through transformers",
                  "tokenizer = AutoTokenizer.from_pretrained(MODEL_DIR)  # pad / bos / eos set",
                  "# without `import admemo` (admemo installed): AutoModel.from_pretrained(MODEL_DIR, trust_remote_code=True)"]
    lines += ["```", "", "Evaluate: `admemo eval --model MODEL_DIR --data DATA_DIR --out EVAL_DIR` (the agent format "
              "comes from this directory).", ""]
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
    """Add (or replace) the eval run written to ``out_dir`` (inside ``model_dir``) in the model's card, keyed by
    its path relative to the model directory (the directory can move). A model directory that cannot be written
    (read-only) is reported in the log, never an error: the eval's own files are written."""
    model_dir = Path(model_dir)
    rel = Path(out_dir).resolve().relative_to(model_dir.resolve()).as_posix()
    entry = {"name": name, "split": split, "out": rel, **{k: summary.get(k) for k in
             ("clips", "memory_mode", "reference_kind", "horizon", "rollouts", "metrics")}}
    try:
        with _locked(model_dir):
            evals = _read_evals(model_dir)
            evals[rel] = entry
            write_json(model_dir / EVAL_FILE, evals)
            write_model_card(model_dir)
    except OSError as e:
        log.warning("%s: model card not updated with this evaluation (%s)", model_dir, e)
