"""``gazeteach heatmap``: an image's saliency-aware gaze heatmap (ETRA'20 / IROS'23) next to the
plain gaze heatmap (a Gaussian per gaze point, the same sigma), for people who want to look."""

from __future__ import annotations

import csv

import numpy as np

from .gbvs import GBVSConfig, gaze_to_map, otsu_roi, saliency_maps, sigma_px


class HeatmapInputError(ValueError):
    pass


def read_gaze_csv(path: str) -> np.ndarray:
    """x,y per row (pixels); extra columns are ignored, a non-numeric first row is a header."""
    rows = []
    try:
        with open(path, newline="") as fh:
            for n, row in enumerate(csv.reader(fh), 1):
                if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
                    continue
                try:
                    rows.append([float(row[0]), float(row[1])])
                except (ValueError, IndexError):
                    if n == 1:
                        continue  # header
                    raise HeatmapInputError(
                        f"{path} line {n}: expected 'x,y' in pixels, got {','.join(row)!r}"
                    ) from None
    except OSError as e:
        raise HeatmapInputError(f"cannot read gaze file {path}: {e.strerror}") from None
    return np.asarray(rows, float).reshape(-1, 2)


def plain_heatmap(shape, gaze_map_xy: np.ndarray, sigma: float) -> np.ndarray:
    h, w = shape
    yy, xx = np.mgrid[0:h, 0:w]
    out = np.zeros((h, w))
    for gx, gy in gaze_map_xy:
        out += np.exp(-((xx - gx) ** 2 + (yy - gy) ** 2) / (2 * sigma * sigma))
    return out / out.max() if out.max() > 0 else out


def _overlay(rgb: np.ndarray, m: np.ndarray, title: str, gaze=None, box=None) -> np.ndarray:
    import cv2

    h, w = rgb.shape[:2]
    big = cv2.resize(np.clip(m, 0, 1).astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    col = cv2.applyColorMap((big * 255).astype(np.uint8), cv2.COLORMAP_JET)[:, :, ::-1]
    out = (0.5 * rgb + 0.5 * col).astype(np.uint8)
    bgr = np.ascontiguousarray(out[:, :, ::-1])
    for x, y in gaze if gaze is not None else []:
        cv2.circle(bgr, (int(round(x)), int(round(y))), 2, (255, 255, 255), -1)
    if box is not None:
        x0, y0, x1, y1 = (int(round(v)) for v in box)
        cv2.rectangle(bgr, (x0, y0), (x1 - 1, y1 - 1), (255, 255, 255), 1)
    cv2.putText(bgr, title, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    return bgr[:, :, ::-1]


def render(rgb: np.ndarray, gaze_px: np.ndarray, method: str = "ga-gbvs", cfg: GBVSConfig | None = None):
    """(side-by-side RGB image, info). Without a gaze point inside the image the right panel is
    plain GBVS and the left one is empty (info['fallback'] says so)."""
    cfg = cfg or GBVSConfig()
    sal = saliency_maps(rgb, cfg, gaze_px, method)
    gm = gaze_to_map(gaze_px, rgb.shape, sal.shape)
    plain = plain_heatmap(sal.shape, gm, sigma_px(sal.shape, cfg))
    g_in = np.asarray(gaze_px, float).reshape(-1, 2)
    h, w = rgb.shape[:2]
    g_in = g_in[
        np.all(np.isfinite(g_in), 1) & (g_in[:, 0] >= 0) & (g_in[:, 0] < w) & (g_in[:, 1] >= 0) & (g_in[:, 1] < h)
    ]
    box = otsu_roi(sal, rgb.shape, g_in if len(g_in) else None)
    info = {
        "gaze_points": int(len(gaze_px)),
        "gaze_in_image": int(len(g_in)),
        "box": box,
        "fallback": None if len(g_in) else "no gaze point inside the image: plain GBVS shown",
    }
    left = _overlay(rgb, plain, "gaze heatmap", g_in)
    right = _overlay(rgb, sal, f"{method if len(g_in) else 'gbvs'} (Otsu box)", g_in, box)
    return np.concatenate([left, right], axis=1), info
