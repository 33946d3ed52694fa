"""Diff two ``admemo reproduce`` output directories: every .md, .json and .npz file, ignoring timings, paths and the
code version string (stage markers under ``stages/`` are left out: they hold only seconds).

    python benchmarks/compare_runs.py OUT_BEFORE OUT_AFTER

Prints each file that differs or exists on one side only, then the counts; exits 1 if anything differs.
"""
import json, re, sys
from pathlib import Path
import numpy as np

a, b = Path(sys.argv[1]).resolve(), Path(sys.argv[2]).resolve()
TIME = re.compile(r"(seconds|_s$|^wall|elapsed|^time)")
SKIP = {"code_version", "environment", "created", "date", "started", "finished", "timestamp"}

def clean(o, root):
    if isinstance(o, dict):
        return {k: clean(v, root) for k, v in o.items() if k not in SKIP and not TIME.search(k)}
    if isinstance(o, list):
        return [clean(v, root) for v in o]
    if isinstance(o, str):
        return o.replace(str(root), "OUT")
    return o

def md(p, root):
    t = p.read_text().replace(str(root), "OUT")
    t = re.sub(r"## Time per stage.*", "", t, flags=re.S)
    return re.sub(r"admemo 0\.1\.0\S*", "admemo", t)

def npz(pa, pb):
    with np.load(pa) as x, np.load(pb) as y:
        return set(x) == set(y) and all(np.array_equal(x[k], y[k]) for k in x)

counts, differ = {".md": 0, ".json": 0, ".npz": 0}, []
for pa in sorted(a.rglob("*")):
    if pa.suffix not in counts or "stages" in pa.relative_to(a).parts:
        continue
    pb = b / pa.relative_to(a)
    counts[pa.suffix] += 1
    if not pb.exists():
        differ.append(f"missing after: {pa.relative_to(a)}"); continue
    if pa.suffix == ".md":
        same = md(pa, a) == md(pb, b)
    elif pa.suffix == ".json":
        same = clean(json.loads(pa.read_text()), a) == clean(json.loads(pb.read_text()), b)
    else:
        same = npz(pa, pb)
    if not same:
        differ.append(f"differs: {pa.relative_to(a)}")
extra = [p for p in b.rglob("*") if p.suffix in counts and "stages" not in p.relative_to(b).parts
         and not (a / p.relative_to(b)).exists()]
print("\n".join(differ + [f"only after: {p.relative_to(b)}" for p in extra]))
print(f"compared {counts}; {len(differ)} differ, {len(extra)} only after")
sys.exit(1 if differ or extra else 0)
