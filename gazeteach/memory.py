"""This process's resident memory, from Linux's /proc/self/status (None elsewhere): what the
benchmarks and the 3D recorder report."""

from __future__ import annotations


def _status_mb(field: str) -> float | None:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(field + ":"):
                    return int(line.split()[1]) / 1024  # kB
    except OSError:
        pass
    return None


def rss_mb() -> float | None:
    """Resident now (VmRSS), MB."""
    return _status_mb("VmRSS")


def peak_rss_mb() -> float | None:
    """The peak since the exec or the last reset_peak_rss (VmHWM), MB. Not getrusage's ru_maxrss:
    Linux carries that over an exec, so a spawned child would report its parent's at the fork."""
    return _status_mb("VmHWM")


def reset_peak_rss() -> None:
    """Start a new peak (Linux: writing 5 to clear_refs resets VmHWM); nothing where it cannot."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
    except OSError:
        pass
