"""Graph-based visual saliency (Harel et al. 2006) with gaze (ETRA'20, IROS'23), on numpy/scipy.

Notation of IROS'23 (seed-saliency.md §1, §3): feature map M on an m x n lattice, edge weight
w(i, j) = |log M(i) / M(j)| * F(i, j), F(i, j) = exp(-|s_i - s_j|^2 / (2 sigma^2)), row-normalised
into a Markov chain T; the activation A is its equilibrium (plain GBVS) or nu T^k from a gaze
start vector nu (GA-GBVS, k = 1). The normalisation step uses w'(i, j) = A(j) F(i, j) the same way
(DGA-GBVS: its start vector from the gaze too, one step). Maps are summed per channel and
normalised to [0, 1].

Both chains are reversible (w is symmetric; w' satisfies detailed balance with
pi_i ∝ A_i (F A)_i), so their equilibria have closed forms: pi ∝ the row sums of w, and
pi' ∝ A * (F A). The sparse path uses them; the dense path (small maps, the reference) finds
the equilibria by power iteration, and the tests check that both agree and that the closed form
is a fixed point.

Sparse graph (ETRA'20 Eq. A.2.8-A.2.9): edges only where F > l, i.e. within the disc of radius
sigma * sqrt(-2 ln l) (the 2 sigma^2 form); rows are renormalised over the kept edges. The
neighbour structure depends only on the map size, so it is built once per size (cached).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np


@dataclass
class GBVSConfig:
    map_width: int = 64  # px, internal map width (the toolbox caps it at 32, ETRA'20 L1924)
    sigma_frac: float = 0.2  # sigma = frac * mean(map width, height); Harel: 1/10 to 1/5 [seed L3690].
    # 1/5: sim label IoU 0.76 vs 0.41 at 1/10 (k = 1; bench saliency --quick)
    threshold: float = 0.05  # l: edges with F <= l are dropped (ETRA'20 Eq. A.2.8; no value given there)
    eps: float = 1e-3  # feature maps are scaled into [eps, 1]: log(0) cannot occur
    floor: float = 1e-4  # added to every dissimilarity: a flat (textureless) map still has a
    # defined, near-uniform equilibrium instead of 0/0 (our choice)
    gabor_wavelengths: tuple = (8.0,)  # px at map resolution: one orientation scale (the seed defers to Harel's
    # Gabor maps). Sim label IoU 0.895 with 8 px, 0.867 with 4 px, 0.886 with both
    # at 1.6x the time (k = 3, bench saliency --quick objects)
    orientations: int = 4  # 0, 45, 90, 135 deg (Itti 1998)
    k: int = 3  # GA-GBVS / DGA-GBVS steps. IROS'23 uses k = 1 and says to adjust it to the
    # gaze data [seed L3717-3719]; with our few fixation points, sim label IoU
    # k=1 0.76, 2 0.57, 3 0.89, 4 0.65, 5 0.90, 7 0.90: odd k end on the ring of
    # dissimilar pixels around the gazed object, even k back inside it (measured)
    graph: str = "separable"  # separable (online default) | sparse (the seed's disc, scipy.sparse) | dense
    bins: int = 16  # separable graph: log-feature bins for |log M_i / M_j| (cc with the dense
    # graph 0.999+ at 64 px, bench saliency)


# ------------------------------------------------------------------ feature maps
def feature_maps(rgb: np.ndarray, cfg: GBVSConfig) -> dict[str, list[np.ndarray]]:
    """Channels of maps at the internal resolution, each scaled into [eps, 1]:
    intensity; colour opponency R-G and B-Y (Itti 1998); Gabor orientation energy at
    ``orientations`` angles and the ``gabor_wavelengths`` scales."""
    import cv2

    img = np.asarray(rgb, np.float32) / 255.0
    h, w = img.shape[:2]
    mw = int(cfg.map_width)
    mh = max(2, int(round(mw * h / w)))
    small = cv2.resize(img, (mw, mh), interpolation=cv2.INTER_AREA)
    r, g, b = small[..., 0], small[..., 1], small[..., 2]
    inten = (r + g + b) / 3.0
    maps = {"intensity": [inten], "colour": [r - g, b - (r + g) / 2.0], "orientation": []}
    for lam in cfg.gabor_wavelengths:
        ks = int(2 * round(lam) + 1)
        for k in range(cfg.orientations):
            th = np.pi * k / cfg.orientations
            kr = cv2.getGaborKernel((ks, ks), 0.5 * lam, th, lam, 1.0, 0.0)
            ki = cv2.getGaborKernel((ks, ks), 0.5 * lam, th, lam, 1.0, np.pi / 2)
            re = cv2.filter2D(inten, cv2.CV_32F, kr, borderType=cv2.BORDER_REFLECT)
            im = cv2.filter2D(inten, cv2.CV_32F, ki, borderType=cv2.BORDER_REFLECT)
            maps["orientation"].append(np.sqrt(re * re + im * im))
    return {c: [_unit(m, cfg.eps) for m in ms] for c, ms in maps.items()}


def _unit(m: np.ndarray, eps: float) -> np.ndarray:
    m = np.asarray(m, np.float64)
    lo, hi = float(m.min()), float(m.max())
    if not np.isfinite(lo) or not np.isfinite(hi) or hi - lo < 1e-12:
        return np.full(m.shape, eps)
    return eps + (1.0 - eps) * (m - lo) / (hi - lo)


# ------------------------------------------------------------------ graphs
def sigma_px(shape, cfg: GBVSConfig) -> float:
    return float(cfg.sigma_frac * (shape[0] + shape[1]) / 2.0)


@lru_cache(maxsize=16)
def _sparse_structure(h: int, w: int, sigma: float, threshold: float):
    """Edges (i, j), i != j, with F(i, j) > threshold, and their F; plus the sparse F itself
    (with the diagonal, for the normalisation step)."""
    from scipy import sparse

    r = sigma * np.sqrt(-2.0 * np.log(threshold))
    R = int(np.floor(r))
    dy, dx = np.mgrid[-R : R + 1, -R : R + 1]
    d2 = (dx * dx + dy * dy).ravel()
    keep = np.exp(-d2 / (2 * sigma * sigma)) > threshold
    dx, dy, d2 = dx.ravel()[keep], dy.ravel()[keep], d2[keep]
    yy, xx = np.mgrid[0:h, 0:w]
    yy, xx = yy.ravel(), xx.ravel()
    rows, cols, fv = [], [], []
    for ox, oy, dd in zip(dx, dy, d2):
        x2, y2 = xx + ox, yy + oy
        ok = (x2 >= 0) & (x2 < w) & (y2 >= 0) & (y2 < h)
        rows.append((yy * w + xx)[ok])
        cols.append((y2 * w + x2)[ok])
        fv.append(np.full(int(ok.sum()), np.exp(-dd / (2 * sigma * sigma))))
    rows, cols, fv = np.concatenate(rows), np.concatenate(cols), np.concatenate(fv)
    n = h * w
    F = sparse.csr_matrix((fv, (rows, cols)), shape=(n, n))
    F.sort_indices()
    # the off-diagonal pattern in CSR order: per map only the data array changes
    off = sparse.csr_matrix((np.ones_like(fv)[rows != cols], (rows[rows != cols], cols[rows != cols])), shape=(n, n))
    off.sort_indices()
    r_nz = np.repeat(np.arange(n), np.diff(off.indptr))
    c_nz = off.indices
    f_nz = np.asarray(F[r_nz, c_nz]).ravel()
    return off.indptr, c_nz, r_nz, f_nz, F


def _dense_F(h: int, w: int, sigma: float) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    p = np.stack([yy.ravel(), xx.ravel()], 1).astype(np.float64)
    d2 = ((p[:, None, :] - p[None, :, :]) ** 2).sum(-1)
    return np.exp(-d2 / (2 * sigma * sigma))


class Graph:
    """The weights of one feature map: sparse (disc neighbourhood) or dense (all pairs)."""

    def __init__(self, m: np.ndarray, cfg: GBVSConfig, sparse: bool | None = None):
        from scipy import sparse as sp

        self.shape = m.shape
        self.sparse = cfg.sparse if sparse is None else sparse
        h, w = m.shape
        s = sigma_px(m.shape, cfg)
        L = np.log(np.asarray(m, np.float64)).ravel()
        n = h * w
        if self.sparse:
            indptr, cols, rows, fv, self.F = _sparse_structure(h, w, s, cfg.threshold)
            wv = (np.abs(L[rows] - L[cols]) + cfg.floor) * fv
            self.W = sp.csr_matrix((wv, cols, indptr), shape=(n, n))
            self.deg = np.add.reduceat(wv, indptr[:-1]) if len(wv) else np.zeros(n)
        else:
            self.F = _dense_F(h, w, s)
            W = (np.abs(L[:, None] - L[None, :]) + cfg.floor) * self.F
            np.fill_diagonal(W, 0.0)
            self.W = W
            self.deg = W.sum(axis=1)

    def transition(self):
        """Row-stochastic T = D^-1 W."""
        if self.sparse:
            from scipy import sparse as sp

            return sp.diags(1.0 / self.deg) @ self.W
        return self.W / self.deg[:, None]

    def step(self, nu: np.ndarray) -> np.ndarray:
        """nu T (row vector) = W (nu / deg), W symmetric."""
        return self.W @ (nu / self.deg)

    def equilibrium(self, tol: float = 1e-12, max_iter: int = 20000) -> np.ndarray:
        if self.sparse:
            return self.deg / self.deg.sum()  # reversible chain: pi ∝ degree
        return _power(self.transition(), tol, max_iter)

    def norm_transition(self, A: np.ndarray):
        """T' with w'(i, j) = A(j) F(i, j), rows normalised (the normalisation step)."""
        if self.sparse:
            from scipy import sparse as sp

            Wn = self.F @ sp.diags(A)
            return sp.diags(1.0 / np.asarray(Wn.sum(axis=1)).ravel()) @ Wn
        Wn = self.F * A[None, :]
        return Wn / Wn.sum(axis=1, keepdims=True)

    def norm_equilibrium(self, A: np.ndarray, tol: float = 1e-12, max_iter: int = 20000) -> np.ndarray:
        if self.sparse:
            p = A * (self.F @ A)  # detailed balance: pi_i ∝ A_i (F A)_i
            return p / p.sum()
        return _power(self.norm_transition(A), tol, max_iter)

    def norm_step(self, nu: np.ndarray, A: np.ndarray) -> np.ndarray:
        """nu T' = A * (F (nu / (F A)))  (F symmetric)."""
        FA = self.F @ A
        return A * (self.F @ (nu / FA))


def _power(T, tol, max_iter) -> np.ndarray:
    n = T.shape[0]
    v = np.full(n, 1.0 / n)
    for _ in range(max_iter):
        v2 = T.T @ v
        v2 /= v2.sum()
        if np.abs(v2 - v).sum() < tol:
            return v2
        v = v2
    return v


@lru_cache(maxsize=16)
def _gauss_factors(h: int, w: int, sigma: float):
    """G_y (h x h) and G_x (w x w) with F = G_y (x) G_x, float32 for BLAS."""
    gy = np.exp(-(np.subtract.outer(np.arange(h), np.arange(h)) ** 2) / (2 * sigma * sigma)).astype(np.float32)
    gx = np.exp(-(np.subtract.outer(np.arange(w), np.arange(w)) ** 2) / (2 * sigma * sigma)).astype(np.float32)
    return gy, gx


class SeparableGraphs:
    """The weights of a stack of feature maps (M, h, w) over the full lattice, evaluated with the
    separable F and binned dissimilarities (module docstring). The public vectors are (M, n);
    inside, stacks are kept row-interleaved, (h, S, w), so that both factor products are single
    contiguous BLAS calls without transposes, in float32."""

    def __init__(self, maps: np.ndarray, cfg: GBVSConfig):
        maps = np.asarray(maps, np.float64)
        if maps.ndim == 2:
            maps = maps[None]
        self.M, h, w = maps.shape
        self.shape, self.n = (h, w), h * w
        self.floor = cfg.floor
        self.gy, self.gx = _gauss_factors(h, w, sigma_px((h, w), cfg))
        K = self.K = max(2, int(cfg.bins))
        L = np.log(maps)
        lo, hi = L.min(axis=(1, 2)), L.max(axis=(1, 2))
        step = np.where(hi - lo > 1e-12, (hi - lo) / (K - 1), 1.0)
        t = np.clip((L - lo[:, None, None]) / step[:, None, None], 0.0, K - 1 - 1e-6)  # position on the levels
        self.level = step
        self.t = t.reshape(self.M, -1)
        ti = t.transpose(1, 0, 2)[:, :, None, :].astype(np.float32)  # (h, M, 1, w)
        lv = np.arange(K, dtype=np.float32)[None, None, :, None]
        dist = np.abs(ti - lv)  # (h, M, K, w)
        # hat weights b_l(i), and the interpolated row of C: sum_k b_k(i) C_kl = step |t_i - l|
        self.B = np.maximum(0.0, 1.0 - dist)
        self.Dw = dist * step.astype(np.float32)[None, :, None, None]
        fr = ti[:, :, 0, :] - np.floor(ti[:, :, 0, :])
        # b(i)^T C b(i): the interpolated self-dissimilarity, removed with the diagonal
        self.self_d = (1 - fr) * fr * 2 * step.astype(np.float32)[None, :, None]  # (h, M, w)
        self._deg = self._W(np.ones((h, self.M, w), np.float32))
        self.deg = self._out(self._deg)

    # layout helpers: (M, n) <-> (h, M, w)
    def _in(self, v):
        h, w = self.shape
        return np.ascontiguousarray(np.asarray(v, np.float32).reshape(-1, h, w).transpose(1, 0, 2))

    def _out(self, v):
        return np.ascontiguousarray(v.transpose(1, 0, 2)).reshape(v.shape[1], self.n).astype(np.float64)

    def _F(self, X: np.ndarray) -> np.ndarray:
        """F applied to every image of a stack X (h, S, w): G_y X G_x."""
        h, S, w = X.shape
        Y = (X.reshape(h * S, w) @ self.gx).reshape(h, S * w)
        return (self.gy @ Y).reshape(h, S, w)

    def F(self, X: np.ndarray) -> np.ndarray:
        """F x for each row of X (B, n)."""
        return self._out(self._F(self._in(X)))

    def _W(self, y: np.ndarray) -> np.ndarray:
        """W y for a stack y (h, M, w); W symmetric, zero diagonal."""
        h, M, w = y.shape
        Z = self._F((self.B * y[:, :, None, :]).reshape(h, M * self.K, w)).reshape(h, M, self.K, w)
        dz = np.einsum("hmkw,hmkw->hmw", self.Dw, Z)
        return dz - self.self_d * y + self.floor * (self._F(y) - y)

    def equilibrium(self) -> np.ndarray:
        return self.deg / self.deg.sum(axis=1, keepdims=True)  # reversible: pi ∝ degree

    def step(self, nu: np.ndarray) -> np.ndarray:
        """nu T = W (nu / deg) per map."""
        return self._out(self._W(self._in(nu) / self._deg))

    def norm_equilibrium(self, A: np.ndarray) -> np.ndarray:
        a = self._in(A)
        p = self._out(a * self._F(a))
        return p / p.sum(axis=1, keepdims=True)

    def norm_step(self, nu: np.ndarray, A: np.ndarray) -> np.ndarray:
        a = self._in(A)
        return self._out(a * self._F(self._in(nu) / self._F(a)))

    def dense_weights(self, m: int = 0) -> np.ndarray:
        """The interpolated W of map m as a dense matrix (small maps; tests)."""
        lv = np.arange(self.K, dtype=np.float64)
        B = np.maximum(0.0, 1.0 - np.abs(self.t[m][:, None] - lv[None, :]))  # (n, K)
        C = np.abs(lv[:, None] - lv[None, :]) * float(self.level[m])
        Fd = np.kron(self.gy.astype(np.float64), self.gx.astype(np.float64))
        W = (B @ C @ B.T + self.floor) * Fd
        np.fill_diagonal(W, 0.0)
        return W


# ------------------------------------------------------------------ gaze
def gaze_start(shape, gaze_map_xy: np.ndarray, cfg: GBVSConfig) -> np.ndarray | None:
    """nu = sum_t F(., g_t) / |F(., g_t)|_1 (IROS'23 Eq. B.4.6), gaze in map coordinates (x, y).
    None when no gaze point is usable."""
    g = np.asarray(gaze_map_xy, float).reshape(-1, 2)
    g = g[np.all(np.isfinite(g), axis=1)]
    if not len(g):
        return None
    h, w = shape
    s = sigma_px(shape, cfg)
    yy, xx = np.mgrid[0:h, 0:w]
    nu = np.zeros(h * w)
    for gx, gy in g:
        f = np.exp(-((xx - gx) ** 2 + (yy - gy) ** 2) / (2 * s * s)).ravel()
        if f.sum() > 0:
            nu += f / f.sum()
    return nu if nu.sum() > 0 else None


# ------------------------------------------------------------------ the three methods
def _combine(per_channel: dict[str, list[np.ndarray]], shape) -> np.ndarray:
    total = np.zeros(shape[0] * shape[1])
    for maps in per_channel.values():
        if maps:
            total += np.mean(maps, axis=0)
    lo, hi = total.min(), total.max()
    out = (total - lo) / (hi - lo) if hi - lo > 1e-15 else np.zeros_like(total)
    return out.reshape(shape)


def saliency_maps(
    rgb: np.ndarray, cfg: GBVSConfig, gaze_px=None, method: str = "gbvs", graph: str | None = None
) -> np.ndarray:
    """Final map at the internal resolution, in [0, 1]. ``gaze_px``: (N, 2+) gaze points in image
    pixels (x, y[, depth]); points outside the image or NaN are ignored. ``method``: gbvs |
    ga-gbvs | dga-gbvs. Without usable gaze, GA/DGA fall back to plain GBVS (documented).
    ``graph``: separable | sparse | dense (default cfg.graph)."""
    if method not in ("gbvs", "ga-gbvs", "dga-gbvs"):
        raise ValueError(f"unknown saliency method {method!r}; use gbvs, ga-gbvs or dga-gbvs")
    graph = graph or cfg.graph
    if graph not in ("separable", "sparse", "dense"):
        raise ValueError(f"unknown graph {graph!r}; use separable, sparse or dense")
    feats = feature_maps(rgb, cfg)
    shape = next(iter(feats.values()))[0].shape
    nu = None
    if method != "gbvs" and gaze_px is not None:
        gm = gaze_to_map(gaze_px, np.asarray(rgb).shape, shape)
        if len(gm):
            nu = gaze_start(shape, gm, cfg)
    dual = method == "dga-gbvs" and nu is not None
    names = [(ch, len(ms)) for ch, ms in feats.items()]
    stack = np.stack([m for ms in feats.values() for m in ms])
    if graph == "separable":
        G = SeparableGraphs(stack, cfg)
        if nu is None:
            A = G.equilibrium()
        else:
            A = np.repeat(nu[None], len(stack), 0)
            for _ in range(cfg.k):
                A = G.step(A)
        A = A / A.sum(axis=1, keepdims=True)
        if dual:
            An = np.repeat((nu / nu.sum())[None], len(stack), 0)
            for _ in range(cfg.k):
                An = G.norm_step(An, A)
        else:
            An = G.norm_equilibrium(A)
        acts = list(An / An.sum(axis=1, keepdims=True))
    else:
        acts = []
        for m in stack:
            G1 = Graph(m, cfg, sparse=graph == "sparse")
            if nu is None:
                A = G1.equilibrium()
            else:
                A = nu.copy()
                for _ in range(cfg.k):
                    A = G1.step(A)
            A = A / A.sum()
            if dual:
                An = nu / nu.sum()
                for _ in range(cfg.k):
                    An = G1.norm_step(An, A)
            else:
                An = G1.norm_equilibrium(A)
            acts.append(An / An.sum())
    out, k = {}, 0
    for ch, cnt in names:
        out[ch], k = acts[k : k + cnt], k + cnt
    return _combine(out, shape)


def gaze_to_map(gaze_px, image_shape, map_shape) -> np.ndarray:
    """Gaze pixels (x, y) of an image -> lattice coordinates; NaN, behind-camera (negative depth
    in a third column) and outside-the-image points are dropped."""
    h, w = image_shape[:2]
    g = np.asarray(gaze_px, float)
    g = g.reshape(-1, g.shape[-1]) if g.size else np.zeros((0, 2))
    ok = np.all(np.isfinite(g), axis=1)
    if g.shape[1] >= 3:
        ok &= g[:, 2] > 0
    ok &= (g[:, 0] >= 0) & (g[:, 0] < w) & (g[:, 1] >= 0) & (g[:, 1] < h)
    g = g[ok, :2]
    return np.stack([(g[:, 0] + 0.5) * map_shape[1] / w - 0.5, (g[:, 1] + 0.5) * map_shape[0] / h - 0.5], 1)


def gbvs(rgb, cfg: GBVSConfig | None = None, graph: str | None = None) -> np.ndarray:
    return saliency_maps(rgb, cfg or GBVSConfig(), None, "gbvs", graph)


def ga_gbvs(rgb, gaze_px, cfg: GBVSConfig | None = None, dual: bool = False, graph: str | None = None):
    return saliency_maps(rgb, cfg or GBVSConfig(), gaze_px, "dga-gbvs" if dual else "ga-gbvs", graph)


# ------------------------------------------------------------------ box
def otsu_roi(saliency: np.ndarray, image_shape, gaze_px=None, max_gap_px: float | None = None):
    """Box (x0, y0, x1, y1) in image pixels of the Otsu foreground of the map (IROS'23 §3.5),
    or None when the map is flat. Stray foreground: with gaze, only connected foreground
    components that hold a gaze point, or come within ``max_gap_px`` of one, are kept (the seed
    keeps every foreground pixel; a distant salient blob would stretch the box)."""
    import cv2

    h, w = image_shape[:2]
    s = np.asarray(saliency, np.float64)
    if not np.all(np.isfinite(s)) or s.max() - s.min() < 1e-12:
        return None
    big = cv2.resize(
        ((s - s.min()) / (s.max() - s.min()) * 255).astype(np.uint8), (w, h), interpolation=cv2.INTER_LINEAR
    )
    _, fg = cv2.threshold(big, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    fg = fg > 0
    if not fg.any():
        return None
    if gaze_px is not None:
        g = np.asarray(gaze_px, float).reshape(-1, 2)
        g = g[np.all(np.isfinite(g), axis=1) & (g[:, 0] >= 0) & (g[:, 0] < w) & (g[:, 1] >= 0) & (g[:, 1] < h)]
        if len(g):
            n, lab = cv2.connectedComponents(fg.astype(np.uint8), connectivity=8)
            gap = max_gap_px if max_gap_px is not None else 0.05 * max(h, w)
            keep = np.zeros(n, bool)
            ys, xs = np.nonzero(fg)
            ls = lab[ys, xs]
            for k in range(1, n):
                sel = ls == k
                d = np.min(np.hypot(xs[sel][:, None] - g[None, :, 0], ys[sel][:, None] - g[None, :, 1]))
                keep[k] = d <= gap
            if keep.any():
                fg = keep[lab]
    ys, xs = np.nonzero(fg)
    return (float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1))
