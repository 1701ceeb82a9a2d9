"""The sim's renderer agrees with the Intrinsics it is given (sim/world.py render): a pixel's
depth, back-projected through its centre, lands on the surface it shows."""

import numpy as np

from gazeteach.geometry import backproject, look_at, transform_points
from sim.world import CameraSpec, SimWorld


def test_back_projected_table_pixels_lie_on_the_table_top():
    w = SimWorld()
    try:
        # rolled about the optical axis, so the table's depth varies along both image axes and a
        # half-pixel error in either shows; coarse, so a pixel is large
        a = np.radians(35.0)
        roll = np.eye(4)
        roll[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
        T = look_at(np.array([1.0, 0.4, 0.7]), np.array([0.6, 0.0, 0.0])) @ roll
        spec = CameraSpec(64, 48, 60.0, 0.05, 4.0)
        _, depth, _ = w.render(T, spec)
        pts, _ = backproject(depth, spec.intrinsics)
        p = transform_points(T, pts)
        x0, x1 = w.cfg.table_x
        y0, y1 = w.cfg.table_y
        top = (p[:, 0] > x0 + 0.05) & (p[:, 0] < x1 - 0.05) & (p[:, 1] > y0 + 0.05) & (p[:, 1] < y1 - 0.05)
        top &= np.abs(p[:, 2]) < 0.05
        assert top.sum() > 1000
        assert np.max(np.abs(p[top, 2])) < 5e-4  # 2.3 mm half a pixel off
    finally:
        w.close()
