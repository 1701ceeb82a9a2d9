"""A depth sensor that fails where real ones do (world.depth_model: d435; "exact" is the renderer's
depth as it is).

Intel RealSense D435 (active IR stereo), applied to a rendered depth image:

- axial noise: RMS error = z^2 * subpixel / (f * baseline) (Intel, "Tuning depth cameras for best
  performance", Grunnet-Jepsen et al., 2019), with the D435's 50 mm baseline (datasheet), a
  subpixel RMS of 0.08 (the paper's typical well-textured value) and the simulated camera's focal
  length in pixels: 0.8 mm at 0.5 m and 3.1 mm at 1 m for the body camera (640 x 480, 50 deg
  high: 515 px);
- no return on dark surfaces: the IR pattern is not seen back from them (our proxy: the rendered
  colour's mean below DARK, a share of white);
- no return on specular (glossy) surfaces, a material property of the sim objects
  (ObjectModel.specular): the projected pattern is mirrored away, and active stereo finds nothing
  to match there (Intel's tuning paper names shiny surfaces among the hard cases);
- edge dropouts and flying pixels where the depth jumps by more than EDGE_JUMP_M: stereo matching
  fails across occlusion boundaries; a share of those pixels has no return, a share takes a depth
  between the two sides (our choices, below);
- depth quantised to the millimetre (the D435's 16-bit depth unit at its default scale).

The noise of a frame comes from its own generator (the caller's), so a seeded session repeats.
"""

from __future__ import annotations

import numpy as np

BASELINE_M = 0.050  # D435 stereo baseline (Intel D400 datasheet)
SUBPIXEL_RMS = 0.08  # px; Intel's tuning white paper: ~0.08 for a well-textured scene
DARK = 0.08  # mean colour (0-1) below which a surface gives no return (our choice: near-black)
EDGE_JUMP_M = 0.03  # a depth step this large between neighbours is an occlusion edge (our choice)
EDGE_DROP = 0.5  # share of edge pixels with no return (our choice)
EDGE_FLYING = 0.25  # share of edge pixels that take a depth between the two sides (our choice)
QUANTUM_M = 0.001  # depth unit


def axial_sigma(z, fx: float) -> np.ndarray:
    """The D435's RMS depth error (m) at depth ``z`` for a camera of focal length ``fx`` px."""
    return np.asarray(z, float) ** 2 * SUBPIXEL_RMS / (fx * BASELINE_M)


def d435(depth: np.ndarray, rgb: np.ndarray, fx: float, rng: np.random.Generator, specular=None) -> np.ndarray:
    """The rendered depth (m, 0 = no return) as a D435 would measure it; ``specular``: the mask of
    pixels on glossy surfaces (SimWorld.specular_mask), which return nothing."""
    z = np.asarray(depth, np.float64)
    valid = z > 0
    out = z + rng.normal(size=z.shape) * axial_sigma(z, fx)
    # occlusion edges: a neighbour (4-connected, the border replicated) more than EDGE_JUMP_M away.
    # The neighbour farthest in depth is the largest or the smallest of the four, so a 3x3 cross
    # dilation and erosion find it (OpenCV: a tenth of the time of stacking the four shifts)
    import cv2

    cross = cv2.getStructuringElement(cv2.MORPH_CROSS, (3, 3))
    far = cv2.dilate(z, cross, borderType=cv2.BORDER_REPLICATE)
    near = cv2.erode(z, cross, borderType=cv2.BORDER_REPLICATE)
    other = np.where(far - z >= z - near, far, near)  # the far side of the edge
    edge = valid & (np.abs(other - z) > EDGE_JUMP_M)
    u = rng.uniform(size=z.shape)
    flying = edge & (u >= EDGE_DROP) & (u < EDGE_DROP + EDGE_FLYING)
    out[flying] = z[flying] + rng.uniform(size=int(flying.sum())) * (other[flying] - z[flying])
    rgb = np.asarray(rgb)
    if rgb.dtype == np.uint8:  # mean / 255 < DARK, in integers
        dark = rgb.sum(axis=2, dtype=np.uint16) < DARK * 255.0 * 3
    else:
        dark = rgb.astype(np.float64).mean(axis=2) / 255.0 < DARK
    gone = (edge & (u < EDGE_DROP)) | dark | ~valid
    if specular is not None:
        gone |= np.asarray(specular, bool)
    out[gone] = 0.0
    out = np.round(np.maximum(out, 0.0) / QUANTUM_M) * QUANTUM_M
    return out.astype(np.float32)
