"""Output grammar of the agent (docs/design.md) and a parser that never raises.

Driving mode (response order ``cot-mem-traj``, the paper's y_drive)::

    <|cot_start|> text <|cot_end|><|mem_start|> text <|mem_end|><|traj_future_start|> <i..>... <|traj_future_end|>

or, in response order ``cot-traj-mem`` (not in the paper; :data:`RESPONSE_ORDERS`), the memory block after the
trajectory. The parser finds each block by its markers, so it reads either order.

VQA mode: ``<|answer_start|> rationale ... Answer: X <|answer_end|>``.
Memory block of the prompt: newest first, one entry per line, ``[-0.4s] <text>``; at most ``T``
entries; an entry that failed to decode is an empty slot and renders as nothing (its line is
dropped, the ages of the others stay true).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from admemo.curation.memory import age_label
from admemo.defaults import WINDOW

COT_START, COT_END = "<|cot_start|>", "<|cot_end|>"
MEM_START, MEM_END = "<|mem_start|>", "<|mem_end|>"
TRAJ_START, TRAJ_END = "<|traj_future_start|>", "<|traj_future_end|>"
HIST_START, HIST_END = "<|traj_history_start|>", "<|traj_history_end|>"
ANS_START, ANS_END = "<|answer_start|>", "<|answer_end|>"
IMAGE = "<|image|>"
SPECIAL_TOKENS = (COT_START, COT_END, MEM_START, MEM_END, TRAJ_START, TRAJ_END, HIST_START, HIST_END,
                  ANS_START, ANS_END, IMAGE)

# token block labels (per token of a response; assigned by admemo.rollout.engine.block_labels, weighted by the
# RL advantages of admemo.training.rl.core and the SFT trajectory weight)
BLOCK_NONE, BLOCK_MEM, BLOCK_TRAJ, BLOCK_VQA = 0, 1, 2, 3
"""0: not trained (prompt/pad); 1: CoT + memory tokens; 2: trajectory tokens; 3: answer tokens."""
PAPER_ORDER = "cot-mem-traj"
"""The paper's driving-response order (y_drive = CoT, memory entry, trajectory): the default everywhere."""
RESPONSE_ORDERS = (PAPER_ORDER, "cot-traj-mem")
"""Order of a driving response's blocks. ``cot-mem-traj``: the paper's y_drive (CoT, memory entry, trajectory).
``cot-traj-mem`` (not in the paper): the entry after the trajectory, so the trajectory is conditioned on the
prompt and the CoT but not on the entry being written, and a deployment gets its control output before the
entry is written (docs/design.md 8f: on the embedded all-way stop it removed most of the memory row's stop gap
after SFT, measured over two SFT seeds)."""

_TRAJ_TOKEN = re.compile(r"<i(\d+)>")


def traj_token(i: int) -> str:
    return f"<i{i}>"


def render_tokens(ids) -> str:
    return "".join(traj_token(int(i)) for i in ids)


def render_driving(cot: str, memory: str, traj_ids, order: str = PAPER_ORDER) -> str:
    """The driving response (the SFT target), its blocks in ``order`` (one of :data:`RESPONSE_ORDERS`)."""
    head, mem = f"{COT_START} {cot} {COT_END}", f"{MEM_START} {memory} {MEM_END}"
    traj = f"{TRAJ_START} {render_tokens(traj_ids)} {TRAJ_END}"
    if order == PAPER_ORDER:
        return head + mem + traj
    if order == "cot-traj-mem":
        return head + traj + mem
    raise ValueError(f"response order {order!r} not in {RESPONSE_ORDERS}")


def driving_end(order: str) -> str:
    """The marker that ends a driving response of ``order``: generation stops there."""
    if order not in RESPONSE_ORDERS:
        raise ValueError(f"response order {order!r} not in {RESPONSE_ORDERS}")
    return TRAJ_END if order == PAPER_ORDER else MEM_END


def render_answer(rationale: str, letter: str) -> str:
    return f"{ANS_START} {rationale} Answer: {letter} {ANS_END}"


def render_memory_block(entries: list[str | None], dt_s: float = 0.4, window: int = WINDOW) -> str:
    """Memory entries oldest first (as written) -> prompt text, newest first, at most ``window``.

    ``None`` (or "") is a slot whose memory failed to decode: it takes its place in time but no line.
    """
    recent = entries[-window:] if window > 0 else []
    lines = []
    for age, text in enumerate(reversed(recent), start=1):
        if text:
            lines.append(f"{age_label(age * dt_s)} {text}")
    return "\n".join(lines)


@dataclass
class Parsed:
    """What a model output contained. ``status`` per part: "ok", "missing", "truncated", "bad"."""

    cot: str | None = None
    memory: str | None = None
    traj_ids: list[int] | None = None
    answer: str | None = None
    rationale: str | None = None
    status: dict[str, str] = field(default_factory=dict)

    def ok(self, part: str) -> bool:
        return self.status.get(part) == "ok"


def _clean_line(text: str) -> bool:
    """Text that may be fed back into a prompt as a memory entry: one line, no special tokens."""
    return "\n" not in text and not any(t in text for t in SPECIAL_TOKENS)


def _span(text: str, start: str, end: str) -> tuple[str | None, str]:
    i = text.find(start)
    if i < 0:
        return None, "missing"
    j = text.find(end, i + len(start))
    if j < 0:
        return text[i + len(start):].strip(), "truncated"
    return text[i + len(start): j].strip(), "ok"


def parse_driving(text: str, n_traj_tokens: int, n_bins: int) -> Parsed:
    """Parse a driving response; never raises. A trajectory is ok only with exactly
    ``n_traj_tokens`` in-range tokens and nothing else between its markers."""
    p = Parsed()
    try:
        text = text if isinstance(text, str) else str(text)
        cot, st = _span(text, COT_START, COT_END)
        if st == "ok" and not _clean_line(cot):
            st = "bad"
        p.cot, p.status["cot"] = (cot if st == "ok" else None), st
        mem, st = _span(text, MEM_START, MEM_END)
        if st == "ok" and not _clean_line(mem):
            st = "bad"
        p.memory, p.status["memory"] = (mem if st == "ok" else None), st
        tr, st = _span(text, TRAJ_START, TRAJ_END)
        if st == "ok":
            ids = [int(m) for m in _TRAJ_TOKEN.findall(tr)]
            rest = _TRAJ_TOKEN.sub("", tr).strip()
            if rest or len(ids) != n_traj_tokens or any(i >= n_bins for i in ids):
                st = "bad"
            else:
                p.traj_ids = ids
        p.status["traj"] = st
    except Exception as e:  # the contract: parsing model output never raises
        p.status["error"] = f"{type(e).__name__}: {e}"
    return p


_ANSWER = re.compile(r"Answer:\s*\(?([A-Z])\)?\s*$")


def parse_answer(text: str, n_options: int) -> Parsed:
    """Parse a VQA response; the answer is ok when 'Answer: X' ends the block with X a valid letter."""
    p = Parsed()
    try:
        body, st = _span(text if isinstance(text, str) else str(text), ANS_START, ANS_END)
        if st == "ok":
            m = _ANSWER.search(body)
            if m and ord(m.group(1)) - ord("A") < n_options:
                p.answer, p.rationale = m.group(1), body[: m.start()].strip()
            else:
                st = "bad"
        p.status["answer"] = st
    except Exception as e:
        p.status["error"] = f"{type(e).__name__}: {e}"
    return p
