"""The reproductions' presets: what ``admemo reproduce --preset NAME`` runs in each world.

:class:`Preset` (all-way stop) and :class:`GeneralPreset` (general driving) hold the data size, the memory horizons
and one typed override object per stage config (:mod:`admemo.reproduce.overrides`: ``SFT(...)`` over
``SFTConfig``'s preset, ``RL(...)``, ``Eval(...)``, ...); a stage left ``None`` is not run. A plain dict given for an
override field (``--overrides``, a JSON config) becomes its typed object. :func:`describe` writes a preset for
``admemo reproduce --help``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from admemo.defaults import WINDOW
from admemo.models.tiny.configuration_tiny import TINY_MODEL
from admemo.reproduce.overrides import (RL, SFT, ClosedLoop, Eval, Learnability, PerceptionCheck, Portability, Pretrain,
                                        coerce)


@dataclass(frozen=True)
class Preset:
    """What one reproduction runs: data size, SFT / RL / eval overrides (field names of SFTConfig, RLConfig,
    EvalConfig on top of their tiny or paper presets), the memory horizons of the App. E ablation."""

    clips: int
    """Accepted clips of the development seed (60/20/20 SFT / RL / validation; the test split is as large as
    validation, from the test world of ``test_seed``)."""
    sft: SFT
    """SFTConfig overrides."""
    rl: RL
    """RLConfig overrides."""
    eval: Eval
    """EvalConfig overrides."""
    horizons: tuple[int, ...]
    """Memory horizons T of the ablation."""
    horizon_clips: int
    """Test clips per ablation point."""
    window: int
    """Memory horizon T of training and of the main evaluation."""
    pretrain: Pretrain | None = None
    """PretrainConfig overrides of the text-only pretraining stage (``admemo train text``) whose model every
    SFT row starts from; None: no pretraining (SFT starts from a new tiny VLA)."""
    perception: SFT | None = None
    """SFTConfig overrides of the perception warm-up (``admemo train sft --task perception``; docs/design.md 8d),
    after the text pretraining and from its model: every SFT row, the learnability check and portability start from the
    warmed-up model. None: not run."""
    learnability: Learnability | None = None
    """LearnabilityConfig overrides of the VQA learnability check (reference memory vs none, same budget),
    run before the tables; None: not run."""
    closed_loop: ClosedLoop | None = None
    """Closed-loop stage (ClosedLoopConfig fields shared by its rows, e.g. max_clips); None: not run."""
    portability: Portability | None = None
    """PortabilityConfig overrides of the Table 4 analogue (a text-only answerer with / without the memory that
    AD-Memo (Ours) writes: the text-pretrained model, frozen, when there is one, else one trained from the SFT rows'
    init); None: not run."""
    modes: tuple[str, ...] = ("none", "cot", "ours")
    """Memory modes trained, each with its SFT rows, its Da Capo row and (cot, ours) its memory-horizon sweep. The
    claims C1-C3 need none and ours; quick leaves the CoT-as-memory rows out (``modes=("none", "ours")``) to stay
    within its 15 minutes, standard and full run all three."""
    memory_use: bool = False
    """Run the memory-use check (:mod:`admemo.eval.memory_use`): AD-Memo's SFT model with another clip's curated
    memory, paired with the "AD-Memo (SFT+ref. mem)" row (one more eval of the test split)."""
    compute_matched: bool = False
    """Train the baselines matched on optimiser steps when AD-Memo has memory-writing samples (``sft["c1"]`` > 0,
    which doubles its steps): No mem. trained for as many steps as AD-Memo, its Da Capo row, and AD-Memo at c1 = 0
    (the paper's all-way setting, as many steps as No mem.); the claims compare AD-Memo with them beside the
    equal-epoch rows."""
    sft_seeds: tuple[int, ...] = ()
    """Extra SFT seeds the preset runs (on top of ``ReproduceConfig.sft_seeds``; :mod:`admemo.eval.seeds`)."""
    rl_seeds: tuple[int, ...] = ()
    """Extra RL seeds the preset runs (on top of ``ReproduceConfig.rl_seeds``)."""
    test_seed: int = 1_000_000
    """Data seed of the test world (:mod:`admemo.data.splits`): the clips the claims are measured on, from a seed no
    development run used (the development choices of these presets, docs/design.md 8e-8i, were measured on the
    clips that are now the validation split of data seed 0)."""
    rl_ablations: bool = True
    """Train and evaluate the Table 2 rows (Capo, Capo + const. scaling, trajectory-level GRPO). quick and standard
    leave them out: one RL seed of a few steps cannot rank the variants, at quick's 2 steps they cost a
    quarter of its time and at standard's 10 about 1.3 ks of stage time (21 min), which would put standard
    over its hour. ``admemo reproduce --rl-ablations True --rl-seeds 1 2`` in the same output directory adds them, over
    three seeds for Da Capo and GRPO, to a finished run."""
    tiny: bool = False
    """Build the stage configs from their CPU presets (``SFTConfig.tiny_preset``, ``RLConfig.tiny_preset``); a tiny
    model in ``sft`` (``sft["tiny"]``) does too (:attr:`tiny_configs`)."""

    def __post_init__(self):
        coerce(self, {"sft": SFT, "rl": RL, "eval": Eval, "pretrain": Pretrain, "perception": SFT,
                      "learnability": Learnability, "closed_loop": ClosedLoop, "portability": Portability})

    @property
    def tiny_configs(self) -> bool:
        """Whether the stage configs start from their CPU presets: ``tiny``, or a tiny model in ``sft``."""
        return self.tiny or "tiny" in self.sft


PRESETS: dict[str, Preset] = {
    # CPU, 2 cores, <= 15 min from a fresh clone with the install (README gives the last measurement). Text
    # pretraining (a short one, a quarter of it memory writing), the perception warm-up (memory writing from the frames
    # alone) and its check, the No mem. and AD-Memo rows of Table 1 (modes: the CoT-as-memory rows are in standard and
    # full) with SFT that rehearses 24 generated text-VQA samples per batch (text_vqa) in length-sorted micro-batches,
    # the learnability check and the closed loop on a few clips; no Table 2 ablations (rl_ablations=False). Measured
    # (docs/design.md 8i): from a new tiny VLA the model does not read memory (learnability fails, reference memory
    # 25.8% MCQ); from the text-pretrained one with rehearsal it does. AD-Memo (SFT+ref. mem) MCQ over SFT seeds 0 / 1
    # on the quick data: text_vqa 8: 43.3% (seed 0); 16: 52.5%; 24: 64.2 / 57.5%; 32: 60.8 / 54.2%
    # (and Avg. ADE up by 0.1-0.5 m); No mem. at 24: 26.7%. Without the warm-up the tiny VLA ignored its frames (8d).
    "quick": Preset(clips=100, tiny=True, sft=SFT(epochs=5.0, tiny=TINY_MODEL, text_vqa=24, micro_batches=4),
                    pretrain=Pretrain(steps=700, curriculum=0.5, memory_writing=0.25), rl_ablations=False,
                    modes=("none", "ours"),
                    perception=SFT(epochs=10.0),
                    rl=RL(steps=2, clips_per_step=4, k=6),
                    eval=Eval(rollouts=6, clips_per_batch=20, max_new_tokens=48, bootstrap=500),
                    horizons=(2, 8, 20), horizon_clips=4, window=20,
                    learnability=Learnability(steps=80, batch_size=8, max_new_tokens=96, eval_clips=20),
                    closed_loop=ClosedLoop(max_clips=6, bootstrap=500, max_new_tokens=48)),
    # CPU, 2 cores: text pretraining first (admemo train text, half of each batch memory writing), the perception
    # warm-up, then the same rows on 300 clips, the learnability check from the pretrained model, the closed loop and
    # portability. SFT (docs/design.md 8g): 6 epochs per row, the memory entry written after the
    # trajectory and eq. 2's memory-writing samples at c1 = 1 (the paper's all-way setting has c1 = 0 and the entry
    # before the trajectory): measured by hand over three SFT seeds, AD-Memo then drives better than no memory and
    # answers better (C2 and C1 after SFT); at 3 epochs, the paper's order and c1 = 0 (this preset before, 3031 s
    # from a fresh clone, docs/experiments/2026-12-17-standard-preset.md) memory drove worse. The Table 2 ablations
    # are left out (rl_ablations=False; from a fresh clone: 74.2 min with them, 46.1 min without on faster cores,
    # the same Table 1 rows; docs/experiments/2026-12-21-standard-reproduction.md):
    # --rl-ablations True --rl-seeds 1 2 adds them to the finished run. Portability's answerer is the text model,
    # frozen (no answerer training; its "no memory" is an empty memory block, the only prompt it knows).
    "standard": Preset(clips=300, tiny=True, sft=SFT(epochs=6.0, tiny=TINY_MODEL, text_vqa=8, micro_batches=4, c1=1.0,
                                           response_order="cot-traj-mem"),
                       rl=RL(steps=10, clips_per_step=6, k=6),
                       eval=Eval(rollouts=6, clips_per_batch=20, max_new_tokens=64, bootstrap=1000),
                       horizons=(2, 8, 20, 30), horizon_clips=20, window=30,
                       pretrain=Pretrain(steps=1500, curriculum=0.5, memory_writing=0.5), perception=SFT(epochs=10.0),
                       learnability=Learnability(steps=300, eval_clips=60),
                       closed_loop=ClosedLoop(max_clips=20, bootstrap=1000), portability=Portability(no_memory="empty_block"),
                       memory_use=True, rl_ablations=False, compute_matched=True),
    "full": Preset(clips=3000, sft=SFT(epochs=2.0), rl=RL(steps=100, clips_per_step=12, k=12),
                   eval=Eval(rollouts=6, clips_per_batch=32, max_new_tokens=64, bootstrap=1000),
                   horizons=(2, 5, 10, 20, 30, 50), horizon_clips=100, window=WINDOW,
                   learnability=Learnability(steps=300), closed_loop=ClosedLoop(bootstrap=1000), memory_use=True),
}

# standard over seeds: 3 SFT seeds x 5 RL seeds of the main rows (No mem., AD-Memo), the Table 2 variants over the 5
# RL seeds when --rl-ablations True; a few hours on 2 cores, resumable like every reproduction (docs/experiments).
PRESETS["seeds"] = dataclasses.replace(PRESETS["standard"], sft_seeds=(1, 2), rl_seeds=(1, 2, 3, 4))


@dataclass(frozen=True)
class GeneralPreset:
    """What the general-driving reproduction runs (field names of SFTConfig / RLConfig / EvalConfig on top of
    their tiny presets for quick / standard, the paper's defaults for full)."""

    clips: int
    """Accepted clips built (60/20/20 SFT/RL/test); the no-graph curation uses the same scenarios."""
    sft: SFT
    """SFTConfig overrides (c1 = 1: the paper's memory-writing weight for general driving)."""
    rl: RL
    """RLConfig overrides."""
    eval: Eval
    """EvalConfig overrides."""
    window: int
    """Memory horizon T of training and evaluation."""
    shard_size: int = 50
    """Scenario seeds per build shard (smaller shards keep both build workers busy on small builds)."""
    portability: Portability | None = None
    """PortabilityConfig overrides of the portability stage (Table 4 analogue): AD-Memo trained again on the same
    curation's unmerged memory (``data_unmerged``), then a frozen answerer (``text_model``: by default the text-pretrained
    model, which never saw a clip's memory or question) answers the test split's hard questions without memory, with the
    curated memory, AD-Memo's own memory and the unmerged-trained model's own memory (paired CIs per question). None: not
    run."""
    pretrain: Pretrain | None = None
    """PretrainConfig overrides of the general text pretraining (``world="general"``: generated memory / question text
    of the decision-graph grammar, easy and hard questions, memory writing; the tokenizer also reads the SFT split's
    text) whose model the perception warm-up and every SFT row start from. None: not run (SFT from a new tiny VLA)."""
    perception: SFT | None = None
    """SFTConfig overrides of the perception warm-up (memory writing from the frames alone, after the text
    pretraining), then the perception check per scene family. None: not run."""
    learnability: Learnability | None = None
    """LearnabilityConfig overrides of the reading check (hard questions, reference memory vs none, from the warmed-up
    model). None: not run."""
    perception_check: PerceptionCheck = PerceptionCheck()
    """Test clips and token budget of the perception check (on the warmed-up model, else on AD-Memo's SFT model)."""
    checks: bool = True
    """Run the perception check (a stage: greedy perception prompts with real and blank frames) and report the driving
    check (No mem. against constant velocity and IDM per family) and the writing check (own memory against the curated
    memory per family; both read the eval outputs)."""
    tiny: bool = False
    """Build the stage configs from their CPU presets; a tiny model in ``sft`` does too (:attr:`tiny_configs`)."""

    def __post_init__(self):
        coerce(self, {"sft": SFT, "rl": RL, "eval": Eval, "pretrain": Pretrain, "perception": SFT,
                      "learnability": Learnability, "portability": Portability, "perception_check": PerceptionCheck})

    @property
    def tiny_configs(self) -> bool:
        """Whether the stage configs start from their CPU presets: ``tiny``, or a tiny model in ``sft``."""
        return self.tiny or "tiny" in self.sft


GENERAL_PRESETS = {
    # CPU, 2 cores: measured 311 s on quiet cores (docs/experiments/2026-12-17-general-driving.md). Driving responses
    # are longer than the all-way stop's (CoT + memory + 16 trajectory tokens: median 46, max ~76 tokens), hence 96
    # new tokens.
    "quick": GeneralPreset(clips=40, tiny=True, shard_size=25, window=20,
                           sft=SFT(epochs=3.0, batch_size=16, tiny=TINY_MODEL, c1=1.0, micro_batches=4),
                           rl=RL(steps=2, clips_per_step=4, k=4, max_new_tokens=96),
                           eval=Eval(rollouts=4, clips_per_batch=8, max_new_tokens=96, bootstrap=500)),
    # CPU, 2 cores: measured 83 min from a fresh clone, goal 60 (docs/experiments/2026-12-22-general-standard.md). As on
    # the all-way world, every SFT row starts from a text-pretrained model (the decision-graph grammar's generated memory
    # and questions, easy and hard, a quarter of each batch memory writing; the development world's config of
    # docs/experiments/2026-12-22-general-capabilities.md, E4, where that model reads curated memory on hard questions),
    # and SFT rehearses 8 generated text-VQA samples per batch (half hard). The reading check (300 steps, the all-way
    # standard's budget) and portability run beside the rows; portability's frozen answerer is the text-pretrained model,
    # whose "no memory" is an empty memory block (it never read a prompt without one).
    "standard": GeneralPreset(clips=150, tiny=True, shard_size=50, window=30,
                              sft=SFT(epochs=3.0, batch_size=16, tiny=TINY_MODEL, c1=1.0, micro_batches=4, text_vqa=8),
                              pretrain=Pretrain(steps=1500, batch_size=16, lr=3e-3, curriculum=0.3, memory_writing=0.25,
                                                hard=0.5, eval_questions=100),
                              learnability=Learnability(steps=300),
                              portability=Portability(no_memory="empty_block"),
                              rl=RL(steps=6, clips_per_step=4, k=6, max_new_tokens=96),
                              eval=Eval(rollouts=6, clips_per_batch=10, max_new_tokens=96, bootstrap=1000)),
    # GPU, paper scale: SFT with Table 7's values, Da Capo one epoch over the RL split (12 clips x 12 rollouts).
    "full": GeneralPreset(clips=3000, window=50, sft=SFT(epochs=2.0, c1=1.0),
                          rl=RL(steps=50, clips_per_step=12, k=12, max_new_tokens=128),
                          eval=Eval(rollouts=6, clips_per_batch=32, max_new_tokens=128, bootstrap=1000)),
}


def describe(p) -> str:
    """``field=value, ...`` of a preset, as ``--help`` lists it."""
    return ", ".join(f"{f.name}={getattr(p, f.name)}" for f in dataclasses.fields(p))


def unknown_fields(cls, overrides) -> list[str]:
    """The names in ``overrides`` that are not fields of the preset class ``cls``."""
    return sorted(set(overrides) - {f.name for f in dataclasses.fields(cls)})
