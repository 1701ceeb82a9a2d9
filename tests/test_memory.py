"""gazeteach.memory: this process's resident memory and its peak, as the benchmarks and the 3D
recorder report them."""

import mmap

from gazeteach.memory import peak_rss_mb, reset_peak_rss, rss_mb

MB = 1024 * 1024


def _resident_block(size: int) -> mmap.mmap:
    """``size`` bytes of fresh anonymous pages, every one written: resident whatever the heap holds.
    (Not a numpy array: malloc may hand back memory freed earlier in this process and still
    resident, and then nothing new becomes resident; CI's worker did so after other tests ran.)"""
    block = mmap.mmap(-1, size, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    page = b"\x01" * MB
    for at in range(0, size, MB):
        block[at : at + MB] = page
    return block


def test_the_peak_follows_what_was_resident_and_starts_again_when_reset():
    reset_peak_rss()
    before = rss_mb()
    assert 0 < before <= peak_rss_mb() + 1.0
    block = _resident_block(64 * MB)
    assert rss_mb() > before + 50
    peak = peak_rss_mb()
    assert peak >= rss_mb() - 1.0
    block.close()  # unmapped: resident memory falls, its peak stays
    assert rss_mb() < peak - 50 and peak_rss_mb() >= peak - 1.0  # (the kernel counts in batches)
    reset_peak_rss()  # the peak starts again from what is resident now, under the 64 MB gone
    assert peak_rss_mb() < peak - 50
