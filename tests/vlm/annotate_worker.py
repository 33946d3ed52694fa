"""A curation worker for the kill -9 test: runs four openai-annotator stages over fake clips, storing every
stage's JSON with the pipeline's StageStore, then prints its counters as JSON.

    python -m tests.vlm.annotate_worker URL CACHE_DIR WORKDIR N_CLIPS   (key in $ADMEMO_TEST_VLM_KEY)
"""

from __future__ import annotations

import json
import sys
from dataclasses import replace
from pathlib import Path

from admemo.blocks import build
from admemo.curation.graph import schemas as s
from admemo.curation.graph.annotators.base import GroundTruth
from admemo.curation.graph.annotators.openai import OpenAIAnnotator
from admemo.curation.graph.stages import StageStore, keyframe_images, ref_of
from admemo.sim.camera import FRONT
from admemo.vlm import VLMConfig
from tests.conftest import make_clip, png_bytes
from tests.vlm.conftest import KEY_ENV

INDEX = 15


def fake_clip(i: int):
    """make_clip with the rig's front camera and frames of its own (clips with equal inputs share requests)."""
    c = make_clip(f"gen-0-{i:06d}", speed=3.0 + i)
    cam = c.cameras[0]
    frames = tuple(png_bytes((k + 50 * i) % 256) for k in range(len(cam.t_s)))
    return replace(c, cameras=(replace(cam, name=FRONT, images=frames),))


def detections():
    return (s.Detection("a0", "car", (s.Box2D(FRONT, 1, 1, 4, 3),)), s.Detection("a1", "car", (s.Box2D(FRONT, 4, 0, 8, 4),)))


def curate(ann: OpenAIAnnotator, clip, workdir: Path) -> StageStore:
    store = StageStore(workdir, clip.clip_id, ann.name)
    gt, ref, images = GroundTruth(clip, INDEX), ref_of(clip, INDEX), keyframe_images(clip, INDEX)

    def stage(name, inp, fn, cls):
        rec = store.load(INDEX, name, inp.to_dict())
        if rec is not None:
            return cls.from_dict(rec["output"])
        out = fn(inp, gt)
        store.save(INDEX, name, inp.to_dict(), out.to_dict())
        return out

    assoc = stage("association", s.AssociationInput(ref, images, detections()), ann.associate, s.Association)
    ev = stage("evidence", s.EvidenceInput(ref, images, assoc.objects, float(clip.ego.speed_mps[INDEX])), ann.gather,
               s.Evidences)
    act = stage("action", s.ActionInput(ref, images, ev.evidences, s.MotionLabel("slow", "keep lane")), ann.act,
                s.FinalAction)
    stage("graph", s.GraphInput(ref, ev.evidences, act), ann.build_graph, s.DecisionGraph)
    (workdir / clip.clip_id / "done").write_text("1")
    return store


def main(argv):
    url, cache, workdir, n = argv[0], Path(argv[1]), Path(argv[2]), int(argv[3])
    ann = OpenAIAnnotator(build(VLMConfig, base_url=url, model="replay-vlm", api_key_env=KEY_ENV, timeout_s=2.0, max_retries=1,
                                    backoff_s=0.01, concurrency=1, cache_dir=cache))
    loads = 0
    for i in range(n):
        loads += curate(ann, fake_clip(i), workdir).loads
    print(json.dumps({"requests": ann.client.stats["requests"], "cache_hits": ann.client.stats["cache_hits"],
                      "stage_loads": loads}))


if __name__ == "__main__":
    main(sys.argv[1:])
