"""Grounded visual prompts: indexed boxes drawn on a frame (App. D.2 "Object Grounding"), for VLM backends."""

from __future__ import annotations

import io

from admemo.curation.graph import schemas as s


def overlay_boxes(png: bytes, boxes: list[tuple[str, s.Box2D]], width_px: int = 1) -> bytes:
    """PNG bytes of ``png`` with each (label, box) drawn as a rectangle and its label at the top-left corner.

    Boxes of other cameras are for other frames: pass only the boxes of this frame's camera.
    """
    from PIL import Image, ImageDraw

    img = Image.open(io.BytesIO(png)).convert("RGB")
    draw = ImageDraw.Draw(img)
    palette = ((255, 64, 64), (64, 200, 255), (255, 220, 0), (120, 255, 120), (255, 120, 255))
    for k, (label, b) in enumerate(boxes):
        col = palette[k % len(palette)]
        draw.rectangle([b.x0, b.y0, max(b.x0, b.x1 - 1), max(b.y0, b.y1 - 1)], outline=col, width=width_px)
        tx, ty = b.x0 + 1, max(0, b.y0 - 10)
        tw = draw.textlength(label)
        draw.rectangle([tx - 1, ty, tx + tw + 1, ty + 10], fill=(0, 0, 0))
        draw.text((tx, ty), label, fill=col)
    buf = io.BytesIO()
    img.save(buf, format="PNG")
    return buf.getvalue()


def indexed_frames(images: tuple[s.FrameImage, ...], detections: tuple[s.Detection, ...],
                   labels: str = "id") -> tuple[s.FrameImage, ...]:
    """Every frame with the detections' boxes of its camera overlaid, labelled by detection id
    (``labels="id"``) or by the detection's 1-based position in ``detections`` (``labels="index"``: short
    labels for small frames; the prompt then lists ``index -> id``)."""
    if labels not in ("id", "index"):
        raise ValueError(f"labels must be 'id' or 'index', got {labels!r}")
    out = []
    for im in images:
        bx = [(d.id if labels == "id" else str(k + 1), b) for k, d in enumerate(detections) for b in d.boxes
              if b.camera == im.camera]
        out.append(s.FrameImage(im.camera, im.t_s, overlay_boxes(im.png, bx) if bx and im.png else im.png))
    return tuple(out)
