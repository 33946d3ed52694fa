"""All-way-stop candidates on real logs: ask an OpenAI-compatible VLM about a clip's front frames.

PhysicalAI-AV has no map, so nothing in the logs says "all-way stop". Before the rule-based
curation (which needs the ego and another car to stop), ``admemo data pai --vlm-url URL --vlm-model M``
asks a VLM :data:`QUESTION` with options yes / no on four frames of the first ``--cameras`` camera
around the ego's slowest moment (the latest frames at or before t_slow - 3, -2, -1, 0 s; a clip that
starts later than that uses what it has), resized to ``vlm_width`` px. A "no" skips the clip
(reason ``vlm_not_allway``); a reply with no option letter skips it as ``vlm_no_answer``.

Client: the shared :class:`admemo.vlm.VLMClient` (retries, key from an environment variable, never logged);
the reply's letter is read by :func:`admemo.vlm.choice.extract_letter`, the rule of the portability answerers.
Resumable twice over: replies are cached on disk (``OUT/vlm_cache``, keyed by the request), and every decision
is appended to ``OUT/vlm_decisions.jsonl`` (one JSON object per line: clip_id, keep, letter, reply), which a
rerun reads first. An endpoint that keeps failing raises :class:`admemo.vlm.EndpointError` and stops the job
(finished shards stay) rather than skipping every clip.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from admemo.data.pai.cameras import camera_frames
from admemo.data.pai.egomotion import read_egomotion, timeline_us
from admemo.data.pai.layout import EGOMOTION, ROLE, PaiDataset, PaiSkip
from admemo.schema.images import decode_frame
from admemo.vlm.choice import extract_letter

QUESTION = ("Look at these front-camera frames from a car. Is the car at, or driving up to, an all-way stop "
            "intersection (a stop sign on every approach, e.g. an 'ALL WAY' plate under the stop sign)?")
OPTIONS = ("yes", "no")
PROMPT = (f"Question: {QUESTION}\nOptions: " + " ".join(f"{chr(ord('A') + i)}. {o}" for i, o in enumerate(OPTIONS))
          + "\nAnswer with the letter of the correct option.")
"""The text sent before the frames (the portability answerers' multiple-choice wording, so cached replies stay)."""
MAX_TOKENS = 64
FRAME_OFFSETS_S = (3.0, 2.0, 1.0, 0.0)


def filter_frames(ds: PaiDataset, clip_id: str, camera: str, width: int) -> np.ndarray:
    """(<=4, H, W, 3) uint8 frames of ``camera`` before and at the ego's slowest moment."""
    ego = read_egomotion(ds.read_member(clip_id, EGOMOTION, ROLE[EGOMOTION]), clip_id, f"{EGOMOTION} of {clip_id}")
    t_us = timeline_us(ego)
    speed = np.where(ego.covered(t_us), np.linalg.norm(ego.velocity_at(t_us), axis=1), np.inf)  # not across holes
    t_slow = (t_us[int(np.argmin(speed))] - t_us[0]) / 1e6
    times = np.maximum(t_slow - np.asarray(FRAME_OFFSETS_S), 0.0)
    cam = camera_frames(ds, clip_id, camera, int(t_us[0]), times, width, strict=False)
    if not cam.images:
        raise PaiSkip(clip_id, "missing_frames", f"{camera}: no frame before t={t_slow:.1f}s for the VLM filter")
    return np.stack([decode_frame(clip_id, cam, i) for i in range(len(cam.images))])


class AllwayFilter:
    """Asks the VLM behind ``client`` (an :class:`admemo.vlm.VLMClient`) whether a clip is an all-way stop."""

    def __init__(self, client, camera: str, width: int, decisions: Path):
        self.client, self.camera, self.width, self.path = client, camera, width, Path(decisions)
        self.known: dict[str, bool] = {}
        if self.path.exists():
            for line in self.path.read_text().splitlines():
                try:
                    d = json.loads(line)
                    self.known[str(d["clip_id"])] = bool(d["keep"])
                except (ValueError, KeyError, TypeError):
                    continue  # a line cut short by a kill: that clip is asked again

    def request_body(self, frames: np.ndarray) -> dict:
        """The chat request: :data:`PROMPT`, then the frames as PNG images (temperature 0, :data:`MAX_TOKENS`)."""
        from admemo.vlm.messages import user_message
        return self.client.body([user_message(PROMPT, np.asarray(frames, np.uint8))])

    def ask(self, frames: np.ndarray) -> tuple[str | None, str, str | None]:
        """(option letter or None, reply text, why there is no letter): a malformed reply is no letter."""
        from admemo.vlm.client import MalformedReply
        try:
            content = self.client.complete(self.request_body(frames), label=QUESTION[:60]).content
        except MalformedReply as e:
            return None, "", str(e)
        letter = extract_letter(content, len(OPTIONS))
        return letter, content.strip(), None if letter else "no option letter in the reply"

    def keep(self, ds: PaiDataset, clip_id: str) -> bool:
        """True if the VLM says yes; PaiSkip(vlm_no_answer) when its reply has no option letter."""
        if clip_id in self.known:
            return self.known[clip_id]
        letter, text, error = self.ask(filter_frames(ds, clip_id, self.camera, self.width))
        if letter is None:
            raise PaiSkip(clip_id, "vlm_no_answer", (error or "no option letter") + f": {text[:120]!r}")
        keep = letter == "A"
        line = json.dumps({"clip_id": clip_id, "keep": keep, "letter": letter, "reply": text[:500]}) + "\n"
        fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)  # one write per line: workers interleave whole lines
        try:
            os.write(fd, line.encode())
        finally:
            os.close(fd)
        self.known[clip_id] = keep
        return keep


def make_filter(cfg) -> AllwayFilter:
    """The filter of a :class:`~admemo.data.pai.build.PaiConfig` with ``vlm_url`` set."""
    from admemo.blocks import Endpoint
    from admemo.vlm.client import VLMClient, VLMConfig

    endpoint = Endpoint(base_url=cfg.vlm_url, api_key_env=cfg.vlm_key_env, concurrency=1)
    client = VLMClient(VLMConfig(endpoint, cfg.vlm_model, cache_dir=cfg.out / "vlm_cache", temperature=0.0,
                                 max_tokens=MAX_TOKENS))
    return AllwayFilter(client, cfg.cameras[0], cfg.vlm_width, cfg.out / "vlm_decisions.jsonl")
