"""GBVS core: dense vs sparse, equilibria, gaze start vector, Otsu box, bad input."""

import numpy as np
import pytest

from gazeteach.saliency.gbvs import (
    GBVSConfig,
    Graph,
    SeparableGraphs,
    feature_maps,
    gaze_start,
    otsu_roi,
    saliency_maps,
)


def _image(seed=0):
    rng = np.random.default_rng(seed)
    img = np.full((120, 160, 3), 120, np.uint8)
    img[40:80, 30:70] = [200, 40, 40]  # a red square on the left
    img[50:90, 100:140] = [40, 60, 200]  # a blue one on the right
    return np.clip(img + rng.normal(0, 4, img.shape), 0, 255).astype(np.uint8)


def test_dense_sparse_and_separable_agree_on_a_small_map():
    cfg = GBVSConfig(map_width=24)
    for method, gaze in (("gbvs", None), ("ga-gbvs", [[50, 60]]), ("dga-gbvs", [[50, 60]])):
        d = saliency_maps(_image(), cfg, gaze, method, graph="dense")
        for graph in ("sparse", "separable"):
            s = saliency_maps(_image(), cfg, gaze, method, graph=graph)
            assert np.corrcoef(s.ravel(), d.ravel())[0, 1] > 0.99, (method, graph)


def test_separable_graph_is_the_interpolated_dense_graph():
    """Its products equal those of the explicit matrix it stands for, that matrix is symmetric
    (so the degree closed form is its equilibrium), and it is close to the exact weights."""
    cfg = GBVSConfig(map_width=16)
    maps = np.stack(feature_maps(_image(), cfg)["colour"])
    S = SeparableGraphs(maps, cfg)
    nu = np.random.default_rng(2).random((len(maps), S.n))
    for m in range(len(maps)):
        W = S.dense_weights(m)
        assert np.allclose(W, W.T)
        T = W / W.sum(axis=1, keepdims=True)
        pi = S.equilibrium()[m]
        assert np.allclose(T.T @ pi, pi, atol=1e-6 * pi.max())
        assert np.allclose(S.step(nu)[m], T.T @ nu[m], rtol=1e-3, atol=1e-8)
        exact = Graph(maps[m], cfg, sparse=False).W
        assert np.corrcoef(W.ravel(), exact.ravel())[0, 1] > 0.98  # 0.991 measured, 16 bins


def test_the_equilibria_are_fixed_points():
    cfg = GBVSConfig(map_width=20)
    m = feature_maps(_image(), cfg)["colour"][0]
    for sparse in (True, False):
        G = Graph(m, cfg, sparse=sparse)
        pi = G.equilibrium()
        assert np.isclose(pi.sum(), 1) and np.abs(G.transition().T @ pi - pi).max() < 1e-12
        A = pi
        pi2 = G.norm_equilibrium(A)
        assert np.abs(G.norm_transition(A).T @ pi2 - pi2).max() < 1e-12
        # one step from any start agrees with the transition matrix
        nu = np.random.default_rng(1).random(m.size)
        assert np.allclose(G.step(nu), G.transition().T @ nu)
        assert np.allclose(G.norm_step(nu, A), G.norm_transition(A).T @ nu)


def test_ga_gbvs_moves_mass_toward_the_gaze():
    cfg = GBVSConfig(map_width=32)
    plain = saliency_maps(_image(), cfg, None, "gbvs")
    left = saliency_maps(_image(), cfg, [[50, 60]], "ga-gbvs")
    right = saliency_maps(_image(), cfg, [[120, 70]], "ga-gbvs")
    h, w = plain.shape

    def left_share(s):
        return s[:, : w // 2].sum() / s.sum()

    assert left_share(left) > left_share(plain) > left_share(right)
    nu = gaze_start((h, w), np.array([[5.0, 5.0], [20.0, 10.0]]), cfg)
    assert np.isclose(nu.sum(), 2.0)  # one unit of mass per gaze point


def test_otsu_box_of_a_known_blob_and_stray_foreground():
    s = np.zeros((60, 80))
    s[20:40, 10:30] = 1.0  # the object, where the gaze is
    s[5:10, 70:78] = 0.9  # a stray salient spot far away
    box_all = otsu_roi(s, (120, 160))
    assert box_all[2] > 150  # without gaze, everything foreground counts (the seed's rule)
    box = otsu_roi(s, (120, 160), gaze_px=[[40, 60]])
    assert box == pytest.approx((20, 40, 60, 80), abs=2)


def test_bad_input_has_defined_results():
    cfg = GBVSConfig(map_width=24)
    flat = np.full((120, 160, 3), 90, np.uint8)
    s = saliency_maps(flat, cfg, None, "gbvs")
    assert np.all(np.isfinite(s))  # no log(0), no 0/0
    g = saliency_maps(flat, cfg, [[80, 60]], "ga-gbvs")
    assert np.all(np.isfinite(g)) and np.unravel_index(g.argmax(), g.shape)[1] in range(9, 15)
    # gaze behind the camera / outside the image / NaN: ignored, GA falls back to plain GBVS
    for bad in ([[-50, 20]], [[1e6, 1e6]], [[np.nan, 3]], np.zeros((0, 2))):
        b = saliency_maps(_image(), cfg, bad, "ga-gbvs")
        assert np.allclose(b, saliency_maps(_image(), cfg, None, "gbvs"))
    assert otsu_roi(np.zeros((10, 10)), (100, 100)) is None  # flat map: no box, not a NaN box
    with pytest.raises(ValueError, match="unknown saliency method"):
        saliency_maps(_image(), cfg, None, "gbvs2")
