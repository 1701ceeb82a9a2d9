"""The D435 depth model (sim/depth.py, world.depth_model d435): its noise statistics match its
parameters, and it fails where a real sensor does (dark surfaces, occlusion edges)."""

import numpy as np
import pytest

from sim.depth import EDGE_DROP, EDGE_FLYING, QUANTUM_M, axial_sigma, d435

FX = 514.7  # px: the body camera (640 x 480, 50 deg high)


@pytest.mark.parametrize("z", [0.5, 1.0])
def test_a_flat_plane_gets_the_axial_noise_of_its_distance(z):
    depth = np.full((480, 640), z, np.float32)
    grey = np.full((480, 640, 3), 128, np.uint8)
    out = d435(depth, grey, FX, np.random.default_rng(0)).astype(float)
    err = out - z
    expected = np.sqrt(axial_sigma(z, FX) ** 2 + QUANTUM_M**2 / 12)  # the noise and the millimetre steps
    assert err.std() == pytest.approx(expected, rel=0.05)
    assert abs(err.mean()) < 2e-4 and (out > 0).all()  # no bias, and a textured plane has no holes
    assert axial_sigma(1.0, FX) / axial_sigma(0.5, FX) == pytest.approx(4.0)  # grows with distance squared


def test_dark_surfaces_and_occlusion_edges_give_no_return():
    depth = np.full((100, 100), 1.0, np.float32)
    depth[40:60, 40:60] = 0.8  # a box 20 cm in front of the wall
    rgb = np.full((100, 100, 3), 160, np.uint8)
    rgb[:, :20] = 10  # a black strip on the wall
    out = d435(depth, rgb, FX, np.random.default_rng(1))
    assert (out[:, :20] == 0).all() and (out[:, 25:35] > 0).all()
    edge = np.zeros((100, 100), bool)  # both sides of the box's outline
    edge[39:61, 39:61] = True
    edge[41:59, 41:59] = False
    e = out[edge]
    dropped, between = np.mean(e == 0), np.mean((e > 0.8 + 0.01) & (e < 1.0 - 0.01))
    assert dropped == pytest.approx(EDGE_DROP, abs=0.1)
    assert 0.3 * EDGE_FLYING < between <= EDGE_FLYING + 0.1  # flying pixels, some near either side
    assert (out[45:55, 45:55] > 0).all()  # the box's inside is measured


def test_a_d435_world_repeats_with_its_seed_and_a_wrong_model_is_refused():
    from sim.backend import SimBackend
    from sim.scenario import ScenarioError, parse_scenario

    base = {"seed": 5, "objects": [{"name": "m", "class": "mug", "xy": [0.5, 0.1]}], "teach": [{"object": "m"}]}
    a = SimBackend(parse_scenario(base | {"world": {"depth_model": "d435"}}, "a"))
    b = SimBackend(parse_scenario(base | {"world": {"depth_model": "d435"}}, "b"))
    exact = SimBackend(parse_scenario(base, "exact"))
    try:
        fa, fb, fe = a.body_camera.capture(), b.body_camera.capture(), exact.body_camera.capture()
        assert np.array_equal(fa.depth, fb.depth)
        assert not np.array_equal(fa.depth, fe.depth)
        holes = (fa.depth == 0) & (fe.depth > 0)
        assert 0 < holes.mean() < 0.1  # edges and dark pixels, not the whole image
    finally:
        for x in (a, b, exact):
            x.close()
    with pytest.raises(ScenarioError, match="world.depth_model = 'kinect'"):
        SimBackend(parse_scenario(base | {"world": {"depth_model": "kinect"}}, "bad"))
