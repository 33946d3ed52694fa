"""Chat messages for OpenAI-compatible endpoints: text and image parts, JSON-schema response formats.

Images travel as ``data:`` URLs in ``image_url`` parts (what vLLM, SGLang and hosted APIs accept),
several per message, in the order given. An ``(H, W, 3)`` uint8 array is encoded as PNG (lossless,
so the request and its cache key are deterministic); already-encoded PNG / JPEG / WebP bytes (e.g.
a clip's camera frames) are sent as they are.

>>> m = user_message("two frames:", np.zeros((2, 4, 4, 3), np.uint8), "now")
>>> [p["type"] for p in m["content"]]
['text', 'image_url', 'image_url', 'text']
"""

from __future__ import annotations

import base64
import io

import numpy as np

from admemo.errors import AdmemoError

_MAGIC = ((b"\x89PNG\r\n\x1a\n", "image/png"), (b"\xff\xd8\xff", "image/jpeg"), (b"RIFF", "image/webp"))


def image_data_url(image) -> str:
    """``data:image/...;base64,...`` of an ``(H, W, 3)`` uint8 array (PNG) or of PNG/JPEG/WebP bytes."""
    if isinstance(image, (bytes, bytearray, memoryview)):
        data = bytes(image)
        mime = next((m for magic, m in _MAGIC if data.startswith(magic)), None)
        if mime is None:
            raise AdmemoError(f"image bytes are not PNG, JPEG or WebP (they start with {data[:8]!r})")
    else:
        from PIL import Image
        a = np.asarray(image)
        if a.ndim != 3 or a.shape[2] not in (3, 4):
            raise AdmemoError(f"an image must be (H, W, 3) uint8, got shape {a.shape}")
        buf = io.BytesIO()
        Image.fromarray(a.astype(np.uint8, copy=False)).save(buf, format="PNG")
        data, mime = buf.getvalue(), "image/png"
    return f"data:{mime};base64," + base64.b64encode(data).decode()


def text_part(text: str) -> dict:
    return {"type": "text", "text": str(text)}


def image_part(image) -> dict:
    return {"type": "image_url", "image_url": {"url": image_data_url(image)}}


def content_parts(*parts) -> list[dict]:
    """Parts in order: ``str`` -> text; bytes or ``(H, W, 3)`` array -> one image; ``(N, H, W, 3)``
    array -> N images; list / tuple -> its items (flattened); None -> nothing."""
    out: list[dict] = []
    for p in parts:
        if p is None:
            continue
        if isinstance(p, str):
            out.append(text_part(p))
        elif isinstance(p, (bytes, bytearray, memoryview)):
            out.append(image_part(p))
        elif isinstance(p, (list, tuple)):
            out.extend(content_parts(*p))
        else:
            a = np.asarray(p)
            out.extend(image_part(f) for f in (a if a.ndim == 4 else a[None]))
    return out


def user_message(*parts) -> dict:
    """A user message of :func:`content_parts`."""
    return {"role": "user", "content": content_parts(*parts)}


def system_message(text: str) -> dict:
    return {"role": "system", "content": str(text)}


def json_schema_format(schema: dict, name: str = "output", strict: bool = True) -> dict:
    """``response_format`` asking for JSON that matches ``schema`` (OpenAI structured outputs; vLLM and
    SGLang honour it with guided decoding). ``name``: letters, digits, ``_`` and ``-`` only."""
    return {"type": "json_schema", "json_schema": {"name": name, "schema": schema, "strict": strict}}
