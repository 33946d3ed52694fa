"""The clips' image codec: camera frames are stored as encoded PNG / JPEG bytes (:class:`~admemo.schema.clip.CameraFrames`)
and decoded to (H, W, 3) uint8 arrays where a prompt, a figure or a filter needs the pixels.

It belongs to the schema, not to a renderer: the simulated worlds encode with :func:`encode_png`, and the prompts,
the portability frames, the VLM filter and the figures decode any clip's frames (simulated or real) with
:func:`decode_image` / :func:`decode_frame`. A frame whose header is intact but whose data is corrupt passes
validation (which reads only the header) and fails here, with the clip, camera and frame named.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image

from admemo.errors import AdmemoError
from admemo.schema.clip import ClipError


def encode_png(img: np.ndarray) -> bytes:
    """PNG bytes of an (H, W, 3) uint8 image (fast compression: frames are written by the thousand)."""
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


class UndecodableImage(AdmemoError):
    """Image bytes that do not decode; ``problem`` says why (the message adds where)."""

    def __init__(self, where: str, problem: str):
        self.problem = problem
        super().__init__(f"{where}: {problem}")


def decode_image(data: bytes, where: str = "image") -> np.ndarray:
    """(H, W, 3) uint8 of PNG/JPEG bytes; UndecodableImage naming ``where`` if they do not decode (a header
    intact over corrupt data passes validation, which reads only the header)."""
    try:
        with Image.open(io.BytesIO(data)) as im:
            return np.asarray(im.convert("RGB"))
    except (OSError, ValueError, SyntaxError, EOFError, Image.DecompressionBombError) as e:
        raise UndecodableImage(where, f"is not a decodable PNG/JPEG ({type(e).__name__}: {e})") from None


def decode_frame(clip_id: str, cam, i: int) -> np.ndarray:
    """Frame ``i`` of camera ``cam`` (a CameraFrames) of clip ``clip_id``; a ClipError names clip, camera and frame."""
    try:
        return decode_image(cam.images[i])
    except UndecodableImage as e:
        raise ClipError(clip_id, f"cameras[{cam.name!r}].images[{i}] (t = {float(cam.t_s[i]):.2f} s)", e.problem) from None
