"""The benchmarks' figures (matplotlib): drawn here, above the library that computes them."""

from __future__ import annotations

import numpy as np


def plot_curves(m: dict, path: str, title: str = ""):
    """The seed's three figures in one PNG: precision-recall at IoU 0.5 per class (and mean),
    AP against the IoU threshold, recall against the IoU threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = m.get("curves")
    if not c:
        raise ValueError("no curves in these metrics (nothing was evaluated)")
    fig, ax = plt.subplots(1, 3, figsize=(13, 3.8), dpi=110)
    r = np.asarray(c["recall_points"])
    stack = []
    for n, p in c["pr50"].items():
        p = np.asarray(p, float)
        p[p < 0] = np.nan
        stack.append(p)
        ax[0].plot(r, p, lw=1, label=n)
    if stack:
        ax[0].plot(r, np.nanmean(stack, axis=0), "k", lw=2.5, label="mean")
    ax[0].set(xlabel="recall", ylabel="precision", title="precision-recall, IoU 0.5", ylim=(0, 1.02))
    ax[0].legend(fontsize=6, ncol=2)
    ax[1].plot(c["iou"], c["ap_vs_iou"], "o-")
    ax[1].set(xlabel="IoU threshold", ylabel="mAP", title="AP vs IoU", ylim=(0, 1))
    ax[2].plot(c["iou"], c["recall_vs_iou"], "o-", color="C2")
    ax[2].set(xlabel="IoU threshold", ylabel="mAR100", title="recall vs IoU", ylim=(0, 1))
    for a in ax:
        a.grid(alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
