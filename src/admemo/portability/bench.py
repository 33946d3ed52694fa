"""``admemo memory bench``: answer LingoQA or WaymoQA questions, with or without AD-Memo memory, and score them.

For each question the answerer gets the **last** ``final_frames`` frames of its segment (LingoQA:
the listed images, in order; WaymoQA: ``frames_root/<token>/`` or ``<token>.mp4``) and, with
``memory_dir``, the entries of ``memory_dir/<segment_id | token>.jsonl`` (a file written by
``admemo memory write``; entries oldest first, the last ``window`` shown). A question whose frames
or memory file is missing is skipped and counted, with its reason. Writes ``answers.jsonl`` (one
row per answered question: id, answer text, letter, error) and ``scores.json``:

- LingoQA: Lingo-Judge accuracy (``judge``: a local copy of wayveai/Lingo-Judge);
- WaymoQA: the official accuracy (correct / parsed) with the unparsed count, overall and per category
  (:func:`admemo.portability.benchmarks.score_waymoqa`). WaymoQA questions are asked with the official prompt
  (system message, ``Question: / Options: / Answer with A/B/C/D only.``, at most 5 new tokens;
  :mod:`admemo.portability.waymoqa_official`), our memory block before ``Question:``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from admemo.blocks import Endpoint
from admemo.defaults import WINDOW
from admemo import atomic
from admemo.errors import AdmemoError, MissingFileError
from admemo.paths import inside
from admemo.schema.io import SkipReport


def last_frames_images(paths: list[Path], n: int) -> np.ndarray:
    """(n', H, W, 3) uint8: the last n of the listed images (n' = min(n, len)); MissingFileError names a missing one."""
    from PIL import Image
    out = []
    for p in paths[-n:]:
        if not Path(p).exists():
            raise MissingFileError(f"{p}: image not found")
        with Image.open(p) as im:
            out.append(np.array(im.convert("RGB")))
    return np.stack(out)


def last_frames_source(path: Path, n: int, fps: float = 10.0) -> np.ndarray:
    from admemo.portability.frames import open_source
    src = open_source(str(path), fps)
    return np.concatenate([src.load(i) for i in range(max(0, len(src.t_s) - n), len(src.t_s))])


def memory_entries(memory_dir: Path, key: str) -> list[str | None]:
    from admemo.portability.writer import read_memory_file
    _, rows = read_memory_file(inside(memory_dir, f"{key}.jsonl"))  # the key is data: never a file out of memory_dir
    return [r["entry"] for r in rows]


@dataclass
class BenchCmd:
    """Answer LingoQA / WaymoQA questions with an answerer (with or without memory files) and score them."""

    benchmark: Literal["lingoqa", "waymoqa"]
    """Which benchmark --data holds: LingoQA's evaluation set (scored by Lingo-Judge) or WaymoQA's video questions
    (scored as the official ``scripts/eval_waymoqa_vllm.py`` does: its ``parse_choice`` and ``_acc``, unparsed replies
    counted apart; :mod:`admemo.portability.waymoqa_official`)."""
    data: Path
    """LingoQA val.parquet, or the WaymoQA JSONL file."""
    out: Path
    """Output directory: answers.jsonl, scores.json, and the openai answerer's cache/."""
    answerer: Literal["openai", "hf"] = "openai"
    """Who answers: an OpenAI-compatible endpoint (--base-url, --model) or a local Hugging Face VLM (--hf-model)."""
    endpoint: Endpoint = field(default_factory=Endpoint)
    """openai: the endpoint, e.g. http://localhost:8000/v1 (key from $OPENAI_API_KEY or --api-key-env; the key itself
    is never written to any file)."""
    model: str | None = None
    """openai: the model name the endpoint serves."""
    hf_model: Path | None = None
    """hf: a local Hugging Face VLM directory."""
    memory_dir: Path | None = None
    """Memory files <segment_id|token>.jsonl (admemo memory write); none = the no-memory row."""
    window: int = WINDOW
    """Memory horizon T: the newest T entries of a memory file are shown to the answerer."""
    frames_root: Path | None = None
    """WaymoQA: folder with <token>/ image folders or <token>.mp4; LingoQA: images root (default: data's folder)."""
    final_frames: int = 1
    """How many of the last frames the answerer sees."""
    answer_index_base: int = 0
    """WaymoQA: answer_index counts from 0 or 1 (the official --answer-index-base)."""
    max_tokens: int | None = None
    """Most new tokens per answer; default: 5 for WaymoQA (the official script), 256 for LingoQA."""
    judge: Path | None = None
    """LingoQA: local Lingo-Judge directory."""
    max_questions: int | None = None
    """Answer only the first N questions (default: all)."""

    def __post_init__(self):
        from admemo import checks
        checks.at_least(self, 1, "final_frames", "window", "max_questions")
        checks.out_dir(self, "out")
        if self.answerer == "openai" and (not self.endpoint.base_url or not self.model):
            raise AdmemoError("--answerer openai needs --base-url and --model")
        if self.answerer == "hf" and self.hf_model is None:
            raise AdmemoError("--answerer hf needs --hf-model DIR")
        if self.benchmark == "lingoqa" and self.judge is None:
            raise AdmemoError("--benchmark lingoqa needs --judge DIR (a local copy of wayveai/Lingo-Judge)")
        if self.benchmark == "waymoqa" and self.frames_root is None:
            raise AdmemoError("--benchmark waymoqa needs --frames-root DIR")

    def make_answerer(self, mosaic: bool = False):
        """mosaic: WaymoQA frames are the official 3x3 mosaics (the system message describes them)."""
        style, system = "admemo", None
        if self.benchmark == "waymoqa":
            from admemo.portability.waymoqa_official import MAX_TOKENS, system_prompt
            style, system = "waymoqa", system_prompt(stride=1, mosaic=mosaic)
        n_new = self.max_tokens or (MAX_TOKENS if style == "waymoqa" else 256)
        if self.answerer == "hf":
            from admemo.portability.answerers import HFAnswerer
            return HFAnswerer(self.hf_model, max_new_tokens=n_new, window=self.window, style=style, system=system)
        from admemo.portability.openai_answerer import OpenAIAnswerer, OpenAIConfig
        return OpenAIAnswerer(OpenAIConfig(self.endpoint, self.model, cache_dir=self.out / "cache", max_tokens=n_new,
                                           window=self.window, style=style, system=system))

    def run(self) -> dict:
        from admemo.portability.benchmarks import (LingoJudge, WaymoQAReport, load_lingoqa, load_waymoqa, score_waymoqa,
                                                   waymoqa_frames_path)
        if self.answerer == "openai":  # refuse an unreachable endpoint, a refused key or an unknown model first
            self.make_answerer().client.check_endpoint()
        rep = WaymoQAReport() if self.benchmark == "waymoqa" else SkipReport()
        if self.benchmark == "lingoqa":
            items = load_lingoqa(self.data, self.frames_root, rep)
        else:
            items = load_waymoqa(self.data, rep, self.answer_index_base)
        items = items[: self.max_questions] if self.max_questions is not None else items
        load_skips = rep.count
        kept, work, specs = [], [], []
        for it in items:
            key = it.segment_id if self.benchmark == "lingoqa" else it.token
            qid = it.question_id if self.benchmark == "lingoqa" else it.item_id
            try:
                spec = None if self.benchmark == "lingoqa" else waymoqa_frames_path(self.frames_root, it.token)
                frames = (last_frames_images(it.images, self.final_frames) if spec is None
                          else last_frames_source(spec, self.final_frames))
                mem = memory_entries(self.memory_dir, key) if self.memory_dir is not None else None
            except AdmemoError as e:
                rep.add(f"question {qid!r}: {e}")
                continue
            kept.append((qid, it))
            specs.append(spec)
            work.append((frames, mem, it.question, None if self.benchmark == "lingoqa" else it.options))
        a = self.make_answerer(mosaic=bool(specs) and all(s is not None and not Path(s).exists() for s in specs))
        answers = a.answer_many(work)
        self.out.mkdir(parents=True, exist_ok=True)
        atomic.write_text(self.out / "answers.jsonl", "".join(
            json.dumps({"id": qid, "text": ans.text, "letter": ans.letter, "error": ans.error}) + "\n"
            for (qid, _), ans in zip(kept, answers)))
        its = [it for _, it in kept]
        if self.benchmark == "lingoqa":
            res = LingoJudge(self.judge).judge(its, [x.text for x in answers])
            scores = {"accuracy": float(np.mean([c for _, c in res])) if res else float("nan"), "n": len(res),
                      "correct": int(sum(c for _, c in res))}
        else:
            scores = score_waymoqa(its, [None if (x.error or "").startswith("malformed") else x.text for x in answers])
            scores["image_questions_left_out"] = rep.image_questions
            scores["answer_index_base"] = self.answer_index_base
        scores.update({"skipped_at_load": load_skips, "skipped_inputs": rep.count - load_skips, "skip_reasons": rep.reasons,
                       "failed_answers": int(sum(x.error is not None for x in answers)),
                       "memory": str(self.memory_dir) if self.memory_dir is not None else None,
                       "answerer": self.answerer, "stats": dict(getattr(a, "stats", {}))})
        atomic.write_json(self.out / "scores.json", scores)
        parsed = f", {scores['unparsed']} unparsed" if "unparsed" in scores else ""
        print(f"{self.benchmark}: accuracy {scores['accuracy']:.3f} on {scores['n']} questions{parsed} "
              f"({rep.count} skipped; memory: {scores['memory'] or 'none'})")
        return scores
