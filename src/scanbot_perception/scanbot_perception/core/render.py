"""PNG rendering of a (C, H, W) map: an overview composite plus one tile per channel."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw


def _flip(a: np.ndarray) -> np.ndarray:
    # rows grow with +y (map frame); images grow downwards
    return a[::-1]


def composite(channels: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
    """(C, H, W) in [0, 1] → (H, W, 3) uint8: unexplored black, explored grey, quality as
    green (best over directions), obstacles white, trajectory red."""
    idx = {n: i for i, n in enumerate(names)}
    quality = [i for n, i in idx.items() if n.startswith("quality_")]
    rgb = np.zeros((*channels.shape[1:], 3), dtype=np.float32)
    rgb[:] = 0.25 * channels[idx["exploration"], :, :, None]
    if quality:
        q = channels[quality].max(axis=0)
        rgb[..., 1] = np.maximum(rgb[..., 1], q)
    obst = channels[idx["obstacle"]]
    rgb = np.maximum(rgb, obst[..., None])
    traj = channels[idx["trajectory"]]
    on = traj > 0
    rgb[on] = np.stack([traj[on], 0.1 * traj[on], 0.1 * traj[on]], axis=1)
    return (_flip(np.clip(rgb, 0, 1)) * 255).astype(np.uint8)


def render_png(
    channels: np.ndarray, names: tuple[str, ...], path: str | Path, max_tile_px: int = 240
) -> Path:
    """Write the composite and every channel (labelled, grey scale) as one PNG; returns path.

    ``channels``: (C, H, W) float in [0, 1]. Tiles are down-sampled by max-pooling to at
    most ``max_tile_px`` so thin walls survive.
    """
    chans = np.asarray(channels, dtype=np.float32)
    if chans.ndim != 3 or chans.shape[0] != len(names):
        raise ValueError(f"channels: expected ({len(names)}, H, W), got {chans.shape}")
    c, h, w = chans.shape
    k = max(1, math.ceil(max(h, w) / max_tile_px))
    hh, ww = h // k, w // k
    pooled = chans[:, : hh * k, : ww * k].reshape(c, hh, k, ww, k).max(axis=(2, 4))
    tiles = [("overview", composite(pooled, names))]
    for i, n in enumerate(names):
        g = (_flip(pooled[i]) * 255).astype(np.uint8)
        tiles.append((n, np.repeat(g[..., None], 3, axis=2)))
    cols = 6
    rows = math.ceil(len(tiles) / cols)
    label_h = 14
    sheet = Image.new("RGB", (cols * (ww + 4), rows * (hh + label_h + 4)), (40, 40, 40))
    draw = ImageDraw.Draw(sheet)
    for j, (name, img) in enumerate(tiles):
        x, y = (j % cols) * (ww + 4), (j // cols) * (hh + label_h + 4)
        sheet.paste(Image.fromarray(img), (x, y + label_h))
        draw.text((x + 2, y), name, fill=(255, 255, 255))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path)
    return path
