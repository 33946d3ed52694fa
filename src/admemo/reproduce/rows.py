"""The rows of the reproductions' tables, each defined once: its name, what was trained, how it is evaluated.

A :class:`Row` names the memory mode its model was trained with (``mode``: none / cot / ours), the training
(``variant``: ``"sft"`` for an SFT-only row, else the RL variant run on the SFT model: dacapo, capo, ...), the memory it
is evaluated with (``reference``: None = the model's own, else the kind of curated memory given to it: memory / cot),
the training data variant (``data``: the general world's hard-question or no-graph curation, the all-way world's
compute-matched runs) and the test question (general world: hard or easy). From these follow the run directory under
OUT (:attr:`Row.run`) and the eval directory under OUT/eval (:attr:`Row.tag`), so a row's name, its training and its
numbers cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

from admemo.agent.memory import TRAINED_MODES, MemoryMode
from admemo.eval.claims import C1_0_ROW, DACAPO_ROW, STEPS_RL_ROW, STEPS_ROW


@dataclass(frozen=True)
class Row:
    """One table row (module docstring)."""

    name: str
    mode: MemoryMode
    """Memory mode the model was trained with (none / cot / ours; a plain string is converted)."""
    variant: str = "sft"
    """``"sft"``: the SFT model; else the RL variant trained from it (dacapo, capo, capo_const, grpo_traj)."""
    reference: str | None = None
    """Evaluated with curated reference memory of this kind (memory / cot); None: with the model's own memory."""
    data: str | None = None
    """Training variant in the run's name (``sft_ours_hard``, ``sft_none_steps``); None: the plain run."""
    question: str | None = None
    """Test questions of the eval (general world: hard / easy); None: the eval's default."""
    eval_tag: str | None = None
    """Eval directory when it is not derived from the rest (the compute-matched SFT rows: their run's name)."""

    def __post_init__(self):
        mode = MemoryMode(self.mode)
        if mode not in TRAINED_MODES:
            raise ValueError(f"row {self.name!r}: a model is trained with memory mode none / cot / ours, not {mode}")
        object.__setattr__(self, "mode", mode)

    @property
    def run(self) -> str:
        """The training run's directory under OUT."""
        data = f"_{self.data}" if self.data else ""
        return f"sft_{self.mode}{data}" if self.variant == "sft" else f"rl_{self.mode}{data}_{self.variant}"

    @property
    def memory_mode(self) -> MemoryMode:
        """``EvalConfig.memory_mode`` of the row's eval."""
        return MemoryMode.reference if self.reference else self.mode

    @property
    def reference_kind(self) -> str:
        """``EvalConfig.reference_kind`` of the row's eval."""
        return self.reference or "memory"

    @property
    def tag(self) -> str:
        """The row's eval directory under OUT/eval (and its stage ``eval_<tag>``)."""
        if self.eval_tag is not None:
            return self.eval_tag
        if self.variant != "sft":
            return self.run
        return f"{self.run}_{self.memory_mode}" + ("_easy" if self.question == "easy" else "")


def tags(rows) -> dict[str, str]:
    """Row name -> eval tag."""
    return {r.name: r.tag for r in rows}


def by_name(rows) -> dict[str, Row]:
    return {r.name: r for r in rows}


# -- the all-way stop (Tables 1 and 2)
SFT_ROWS = (Row("No mem. (SFT only)", "none"), Row("CoT mem. (SFT only)", "cot"), Row("AD-Memo (SFT only)", "ours"),
            Row("CoT mem. (SFT+ref. mem)", "cot", reference="cot"),
            Row("AD-Memo (SFT+ref. mem)", "ours", reference="memory"))
"""Table 1's SFT rows (those of the preset's memory modes run)."""
RL_ROWS = (Row("No mem. (SFT+Da Capo)", "none", "dacapo"), Row("CoT mem. (SFT+Da Capo)", "cot", "dacapo"),
           Row("AD-Memo (Ours)", "ours", "dacapo"))
"""Table 1's Da Capo rows."""
ABLATION_ROWS = (Row("Capo (no std)", "ours", "capo"), Row("Capo + const. scaling", "ours", "capo_const"),
                 Row("GRPO (traj-level reward)", "ours", "grpo_traj"))
"""Table 2's variants besides Da Capo (whose row is AD-Memo (Ours), named :data:`DACAPO_ROW` there)."""
MATCHED_ROWS = (Row(STEPS_ROW, "none", data="steps", eval_tag="sft_none_steps"),
                Row(C1_0_ROW, "ours", data="c1_0", eval_tag="sft_ours_c1_0"),
                Row(STEPS_RL_ROW, "none", "dacapo", data="steps"))
"""The compute-matched rows (``Preset.compute_matched``)."""
ALLWAY_ROWS = SFT_ROWS + RL_ROWS + ABLATION_ROWS + MATCHED_ROWS
ROW_TAGS = tags(ALLWAY_ROWS)
"""Row name -> its eval directory under OUT/eval (the base seed's run)."""
TABLE2_ROWS = {DACAPO_ROW: "AD-Memo (Ours)", **{r.name: r.name for r in ABLATION_ROWS},
               "AD-Memo (SFT only)": "AD-Memo (SFT only)"}
"""Table 2: its line -> the row it shows."""
MEMORY_ROWS = ("AD-Memo (SFT only)", "AD-Memo (SFT+ref. mem)", "AD-Memo (Ours)", "CoT mem. (SFT only)")
"""Rows of the memory-fidelity table."""
MATCHED_TABLE = ("No mem. (SFT only)", STEPS_ROW, "AD-Memo (SFT only)", C1_0_ROW, "No mem. (SFT+Da Capo)", STEPS_RL_ROW,
                 "AD-Memo (Ours)")
"""Rows of the compute-matched table, in its order."""
FRAMES_TABLE_ROWS = ("No mem. (SFT only)", STEPS_ROW, "AD-Memo (SFT only)", "AD-Memo (SFT+ref. mem)", "No mem. (SFT+Da Capo)",
                     "AD-Memo (Ours)")
"""Model rows of the frames-only table (those present; :func:`admemo.eval.claims.frames_only_section`)."""
QUALITATIVE_ROWS = (("no memory", "none"), ("CoT as memory", "cot"), ("AD-Memo", "ours"))
"""Qualitative figure: its label -> the memory mode whose Da Capo model it shows."""
TABLE1_KEYS = ["min_ade", "avg_ade", "ml_ade", "stop_sr", "go_sr", "d_pos", "d_dur", "roll", "mcq_acc", "mcq_acc_wait"]

# -- general driving (Table 3 and its checks)
TABLE3_ROWS = (Row("No mem. (SFT only)", "none", question="hard"), Row("CoT mem. (SFT only)", "cot", question="hard"),
               Row("AD-Memo (SFT only)", "ours", question="hard"),
               Row("AD-Memo (SFT+ref. mem)", "ours", reference="memory", question="hard"),
               Row("No mem. (SFT+Da Capo)", "none", "dacapo", question="hard"),
               Row("AD-Memo (Ours)", "ours", "dacapo", question="hard"))
"""Table 3's rows, evaluated on the test split's hard questions."""
GENERAL_EXTRA_ROWS = (Row("AD-Memo (SFT only), test easy", "ours", question="easy"),
                      Row("AD-Memo (SFT only), train hard", "ours", data="hard", question="hard"),
                      Row("AD-Memo (SFT only), train hard, test easy", "ours", data="hard", question="easy"),
                      Row("AD-Memo (SFT only), no decision graph", "ours", data="nograph", question="hard"))
"""The overfitting check's and the decision-graph ablation's rows."""
GENERAL_ROWS = TABLE3_ROWS + GENERAL_EXTRA_ROWS
