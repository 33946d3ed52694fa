"""One synthetic PhysicalAI-AV copy per test session (written in < 1 s), plus the generating motions."""

from __future__ import annotations

import pytest


@pytest.fixture(scope="session")
def pai_root(tmp_path_factory):
    pytest.importorskip("av")
    from .fixture import allway_clip, circle_clip, write_fixture

    clips = [allway_clip("aws-a"), allway_clip("aws-b", side=-1, h0=-1.2), allway_clip("aws-c", h0=2.5), circle_clip()]
    root = write_fixture(tmp_path_factory.mktemp("pai"), clips)
    return root, {c.clip_id: c for c in clips}


@pytest.fixture(scope="session")
def pai_batch_root(tmp_path_factory):
    """Three all-way stops, a circle drive (never stops), a 5 s clip, and a clip in a truncated chunk."""
    pytest.importorskip("av")
    from .fixture import allway_clip, circle_clip, write_fixture

    short = allway_clip("short")
    short.duration = 5.0
    trunc = allway_clip("trunc")
    trunc.chunk = 1
    clips = [allway_clip("aws-a", short=True), allway_clip("aws-b", side=-1, h0=-1.2, short=True),
             allway_clip("aws-c", h0=2.5, short=True), circle_clip(), short, trunc]
    root = write_fixture(tmp_path_factory.mktemp("pai_batch"), clips)
    p = root / "labels/egomotion/egomotion.chunk_0001.zip"
    p.write_bytes(p.read_bytes()[:100])
    return root
