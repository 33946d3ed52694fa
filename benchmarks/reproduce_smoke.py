"""The smallest reproduction the tests use, both worlds in one call: the reduced all-way config of
tests/reproduce/test_allway.py and the reduced general config of tests/reproduce/test_general.py.

    OMP_NUM_THREADS=1 python benchmarks/reproduce_smoke.py OUT

About 2 min on 2 CPU cores. With ``PYTHONPATH=<checkout>/src`` it runs another checkout's code (also one from before
the reproduction moved to ``admemo.reproduce``); ``benchmarks/compare_runs.py`` then diffs two such outputs.
"""
import sys, time
from pathlib import Path
import admemo
print("admemo from", admemo.__file__, flush=True)
try:
    from admemo.reproduce import ReproduceConfig, reproduce
except ImportError:
    from admemo.eval.reproduce import ReproduceConfig, reproduce

SMALL = dict(hidden_size=32, num_layers=2, num_heads=2, intermediate_size=64)
OV = dict(clips=10, window=8, horizons=(2,), horizon_clips=1,
          sft=dict(epochs=1.0, max_steps=3, tiny=SMALL, batch_size=8, c1=1.0),
          rl=dict(steps=1, clips_per_step=2, k=2, max_new_tokens=10, accum_rows=64, micro_batch=32),
          eval=dict(rollouts=2, clips_per_batch=4, max_new_tokens=10, bootstrap=20),
          pretrain=dict(steps=3, batch_size=2, corpus_episodes=20, eval_questions=4, warmup_steps=1),
          perception=dict(epochs=1.0, max_steps=2, batch_size=8),
          learnability=dict(steps=2, batch_size=2, eval_clips=2, max_new_tokens=8, n_boot=20),
          closed_loop=dict(max_clips=1, bootstrap=10, max_new_tokens=10),
          portability=dict(train_steps=2, max_clips=2, n_boot=20, max_new_tokens=8), memory_use=True,
          modes=("none", "ours"), compute_matched=True, test_seed=77)
GSMALL = dict(hidden_size=32, num_layers=1, num_heads=2, intermediate_size=64)
GOV = dict(clips=10, shard_size=14, window=8,
           sft=dict(epochs=1.0, max_steps=1, tiny=GSMALL, batch_size=8, c1=1.0),
           rl=dict(steps=1, clips_per_step=1, k=2, max_new_tokens=8, accum_rows=64, micro_batch=32),
           eval=dict(rollouts=2, clips_per_batch=4, max_new_tokens=8, bootstrap=20),
           portability=dict(max_new_tokens=4, memory_max_new_tokens=4, n_boot=20, no_memory="empty_block"),
           pretrain=dict(steps=2, batch_size=2, corpus_episodes=10, eval_questions=2, memory_writing=0.5),
           perception=dict(max_steps=1, batch_size=4), perception_check=dict(clips=1, max_new_tokens=4),
           learnability=dict(steps=1, batch_size=2, eval_clips=2, max_new_tokens=4, n_boot=20))
out = Path(sys.argv[1])
t = time.time()
reproduce(ReproduceConfig(out=out, world="both", overrides=OV, general_overrides=GOV, workers=1, lanes=1,
                          vqa_lams=(1.0, 0.5), sft_seeds=(0, 2)))
print(f"WALL {time.time() - t:.1f}", flush=True)
