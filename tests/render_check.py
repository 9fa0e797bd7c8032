"""Reading a screenshot of a recording the way a reviewer does: is there a picture, is the
pendulum inside the 3D view, is each panel there with its own series (by their colours, which
:data:`riplmi.review.recording.COLORS` fixes)."""

from __future__ import annotations

import numpy as np

# the viewer's notices in the top-right corner (software renderer, gRPC port) cover this box
TOASTS = (0.79, 1.0, 0.0, 0.37)


def load(png: str) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(png).convert("RGB")).astype(int)


def mask_of(img: np.ndarray, color, tol: int = 40) -> np.ndarray:
    """Pixels within ``tol`` of ``color`` in every channel."""
    return (np.abs(img - np.asarray(color)[None, None, :]) <= tol).all(axis=2)


def bbox(mask: np.ndarray):
    """(x0, x1, y0, y1) of the true pixels, or None."""
    ys, xs = np.nonzero(mask)
    if not len(xs):
        return None
    return int(xs.min()), int(xs.max()), int(ys.min()), int(ys.max())


def cell(img: np.ndarray, x0: float, x1: float, y0: float, y1: float, margin: float = 0.1) -> np.ndarray:
    """The part of ``img`` inside fractions ``x0..x1``, ``y0..y1`` of its size, shrunk by
    ``margin`` of the cell on each side, with the notices' box blanked."""
    H, W = img.shape[:2]
    dx, dy = (x1 - x0) * margin, (y1 - y0) * margin
    out = img.copy()
    tx0, tx1, ty0, ty1 = TOASTS
    out[int(ty0 * H):int(ty1 * H), int(tx0 * W):int(tx1 * W)] = 0
    return out[int((y0 + dy) * H):int((y1 - dy) * H), int((x0 + dx) * W):int((x1 - dx) * W)]


def count(img: np.ndarray, color, tol: int = 40) -> int:
    return int(mask_of(img, color, tol).sum())


def pendulum_mask(img: np.ndarray) -> np.ndarray:
    """The pendulum's magenta, lit or in shade: red and blue high, green low."""
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    return (r > 120) & (b > 80) & (g < 70) & (r - g > 90) & (b - g > 60)
