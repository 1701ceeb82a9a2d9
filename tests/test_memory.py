"""gazeteach.memory: this process's resident memory and its peak, as the benchmarks and the 3D
recorder report them."""

import numpy as np

from gazeteach.memory import peak_rss_mb, reset_peak_rss, rss_mb


def test_the_peak_follows_what_was_resident_and_starts_again_when_reset():
    reset_peak_rss()
    before = rss_mb()
    assert 0 < before <= peak_rss_mb() + 1.0
    block = np.ones(64 * 1024 * 1024 // 8)  # 64 MB, touched
    assert rss_mb() > before + 50
    peak = peak_rss_mb()
    assert peak >= rss_mb() - 1.0
    del block  # a large array is unmapped when freed: resident memory falls, its peak stays
    assert rss_mb() < peak - 50 and peak_rss_mb() >= peak - 1.0  # (the kernel counts in batches)
    reset_peak_rss()  # the peak starts again from what is resident now, under the 64 MB gone
    assert peak_rss_mb() < peak - 50
