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


#: What the grey tiles mean, per channel group (the legend under the sheet).
GROUP_LEGEND = (
    ("obstacle", "obstacle: 1 = an obstacle in the robot's height band"),
    ("exploration", "exploration: 1 = observed (free or occupied)"),
    ("quality_", "quality_k: best view quality from direction bin k (paper eq. 1), 0 to 1"),
    ("semantic_", "semantic_<category>: 1 = a surface of that category seen here"),
    ("trajectory", "trajectory: 1 = the robot is here now, decaying with primitive steps"),
)
OVERVIEW_LEGEND = (((0, 0, 0), "unexplored"), ((64, 64, 64), "explored"),
                   ((0, 255, 0), "quality (best direction)"), ((255, 255, 255), "obstacle"),
                   ((255, 26, 26), "trajectory"))  # fmt: skip


def known_bbox(channels: np.ndarray, names: tuple[str, ...], margin: int = 0):
    """(row0, row1, col0, col1) of the cells anything is known of (explored, obstacle or
    trajectory), grown by ``margin`` cells and clipped to the map; None when nothing is."""
    idx = {n: i for i, n in enumerate(names)}
    known = np.zeros(channels.shape[1:], bool)
    for n in ("exploration", "obstacle", "trajectory"):
        if n in idx:
            known |= channels[idx[n]] > 0
    rows, cols = np.nonzero(known.any(axis=1))[0], np.nonzero(known.any(axis=0))[0]
    if not len(rows):
        return None
    h, w = known.shape
    return (max(0, rows[0] - margin), min(h, rows[-1] + 1 + margin),
            max(0, cols[0] - margin), min(w, cols[-1] + 1 + margin))  # fmt: skip


def _scale_bar_m(width_m: float) -> float:
    """A round bar length (1, 2, 5 × 10^k m) of about a fifth of the tile."""
    target = max(width_m / 5.0, 1e-3)
    k = math.floor(math.log10(target))
    return min((b * 10**k for b in (1, 2, 5, 10)), key=lambda b: abs(b - target))


def render_png(
    channels: np.ndarray,
    names: tuple[str, ...],
    path: str | Path,
    max_tile_px: int = 240,
    cell_m: float | None = None,
    crop_margin_m: float = 1.0,
    min_tile_px: int = 160,
) -> Path:
    """Write the composite and every channel (labelled, grey scale) as one PNG; returns path.

    ``channels``: (C, H, W) float in [0, 1]. With ``cell_m`` (the cell size) the tiles are
    cropped to the known area plus ``crop_margin_m`` and the overview gets a scale bar; a
    legend for the overview's colours and each channel group is drawn under the sheet. Tiles
    are down-sampled by max-pooling to at most ``max_tile_px`` so thin walls survive, and a
    small crop is enlarged (nearest) to at least ``min_tile_px``.
    """
    chans = np.asarray(channels, dtype=np.float32)
    if chans.ndim != 3 or chans.shape[0] != len(names):
        raise ValueError(f"channels: expected ({len(names)}, H, W), got {chans.shape}")
    if cell_m is not None and not (math.isfinite(cell_m) and cell_m > 0):
        raise ValueError(f"cell_m: must be a positive cell size in metres, got {cell_m}")
    if cell_m is not None:
        box = known_bbox(chans, names, margin=int(round(crop_margin_m / cell_m)))
        if box is not None:
            r0, r1, c0, c1 = box
            chans = chans[:, r0:r1, c0:c1]
    c, h, w = chans.shape
    k = max(1, math.ceil(max(h, w) / max_tile_px))
    hh, ww = h // k, w // k
    if hh == 0 or ww == 0:  # a crop thinner than one pooled cell: pool less
        k, hh, ww = 1, h, w
    pooled = chans[:, : hh * k, : ww * k].reshape(c, hh, k, ww, k).max(axis=(2, 4))
    up = max(1, min_tile_px // max(hh, ww))
    if up > 1:
        pooled = pooled.repeat(up, axis=1).repeat(up, axis=2)
        hh, ww = hh * up, ww * up
    tiles = [("overview", composite(pooled, names))]
    for i, n in enumerate(names):
        g = (_flip(pooled[i]) * 255).astype(np.uint8)
        tiles.append((n, np.repeat(g[..., None], 3, axis=2)))
    cols = 6
    rows = math.ceil(len(tiles) / cols)
    label_h = 14
    legend_h = 16 * (len(GROUP_LEGEND) + 2)
    sheet_w = max(cols * (ww + 4), 520)
    sheet = Image.new("RGB", (sheet_w, rows * (hh + label_h + 4) + legend_h), (40, 40, 40))
    draw = ImageDraw.Draw(sheet)
    for j, (name, img) in enumerate(tiles):
        x, y = (j % cols) * (ww + 4), (j // cols) * (hh + label_h + 4)
        sheet.paste(Image.fromarray(img), (x, y + label_h))
        draw.text((x + 2, y), name, fill=(255, 255, 255))
    if cell_m is not None:  # scale bar in the overview tile, bottom left
        tile_m = ww * k / up * cell_m
        bar_m = _scale_bar_m(tile_m)
        bar_px = int(round(bar_m / (cell_m * k / up)))
        x0, y0 = 6, label_h + hh - 8
        draw.rectangle([x0, y0, x0 + bar_px, y0 + 3], fill=(255, 255, 0))
        draw.text((x0, y0 - 12), f"{bar_m:g} m", fill=(255, 255, 0))
    y = rows * (hh + label_h + 4) + 2
    x = 4
    for color, text in OVERVIEW_LEGEND:
        draw.rectangle([x, y + 2, x + 10, y + 12], fill=color, outline=(128, 128, 128))
        draw.text((x + 14, y), text, fill=(255, 255, 255))
        x += 22 + 7 * len(text)
    y += 16
    for gx in range(100):  # the grey scale of the channel tiles
        v = int(255 * gx / 99)
        draw.line([(4 + gx, y + 2), (4 + gx, y + 12)], fill=(v, v, v))
    draw.text((108, y), "channel tiles: 0 (black) to 1 (white)", fill=(255, 255, 255))
    for prefix, text in GROUP_LEGEND:
        if any(n.startswith(prefix) for n in names):
            y += 16
            draw.text((4, y), text, fill=(200, 200, 200))
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sheet.save(path)
    return path
