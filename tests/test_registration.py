"""Wrist registration (gazeteach/registration.py): the segmented cloud moved onto the surface the
wrist views see, when a body camera calibration error put it beside the object."""

import numpy as np
import pytest

from gazeteach.config import LabelConfig
from gazeteach.registration import register_to_wrist, register_translation


def _cylinder(n, rng, front_only=False, r=0.04, h=0.1, c=(0.5, 0.1)):
    """Points on a closed vertical cylinder's side and top (a can); ``front_only``: the side's half
    facing -x (the body camera's) and the top."""
    side, top = n * 3 // 4, n - n * 3 // 4
    a = rng.uniform(np.pi / 2, 3 * np.pi / 2, side) if front_only else rng.uniform(0, 2 * np.pi, side)
    pts = [np.stack([c[0] + r * np.cos(a), c[1] + r * np.sin(a), rng.uniform(0.0, h, side)], axis=1)]
    rr, b = r * np.sqrt(rng.uniform(0, 1, top)), rng.uniform(0, 2 * np.pi, top)
    pts.append(np.stack([c[0] + rr * np.cos(b), c[1] + rr * np.sin(b), np.full(top, h)], axis=1))
    return np.concatenate(pts)


def test_the_translation_of_a_partial_cloud_onto_the_whole_surface_is_found():
    rng = np.random.default_rng(1)
    seen = _cylinder(4000, rng)  # the wrist views go round the object
    cloud = _cylinder(500, rng, front_only=True) + [0.022, -0.017, 0.006]  # the body camera's side, 3 cm off
    r = register_translation(cloud, seen)
    assert np.allclose(r["t"], [-0.022, 0.017, -0.006], atol=0.002)
    assert r["matched"] > 0.95 and r["rms_m"] < 0.003
    assert register_translation(cloud, np.zeros((0, 3)))["matched"] == 0.0  # nothing seen: nothing moved


def _views_of(points, cams=4):
    """Depth images of ``points`` from cameras around them (a pinhole 160x120 at 0.4 m)."""
    from gazeteach.geometry import Intrinsics, invert, look_at, project, transform_points

    K = Intrinsics.from_fov(160, 120, 60.0)
    out = []
    centre = points.mean(0)
    for k in range(cams):
        a = 2 * np.pi * k / cams
        eye = centre + 0.4 * np.array([np.cos(a), np.sin(a), 0.6])
        T = look_at(eye, centre)
        uv, z = project(transform_points(invert(T), points), K)
        depth = np.zeros((K.height, K.width))
        col, row = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
        ok = (z > 0) & (col >= 0) & (col < K.width) & (row >= 0) & (row < K.height)
        for c, rr, zz in sorted(zip(col[ok], row[ok], z[ok]), key=lambda x: -x[2]):
            depth[rr, c] = zz  # nearest wins
        out.append((depth, T, K))
    return out


@pytest.mark.parametrize(
    "offset, applied, why",
    [
        ([0.02, -0.015, 0.0], True, "moved onto"),
        ([0.003, 0.0, 0.0], False, "already lies"),  # within the segmentation's own error: left
        ([0.0, 0.3, 0.0], False, "lies on the surface"),  # another place altogether: nothing matches
    ],
)
def test_the_offset_is_applied_only_when_it_is_a_calibration_error(offset, applied, why):
    rng = np.random.default_rng(2)
    obj = _cylinder(6000, rng)
    views = _views_of(obj)
    cloud = _cylinder(400, rng, front_only=True) + offset
    lo, hi = cloud.min(0), cloud.max(0)
    r = register_to_wrist(cloud, views, lo, hi, LabelConfig())
    assert r["applied"] is applied and why in r["why"]
    if applied:
        assert np.allclose(r["t"], -np.asarray(offset), atol=0.003)
