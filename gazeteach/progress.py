"""Progress of long work (training, pretraining, benchmarks): a tqdm bar on a terminal; on a log
(CI, a file) a plain line every ``log_every`` of the way, so the text stays readable."""

from __future__ import annotations

import sys


class Progress:
    """``Progress(label)(it, total, loss=None)``: the callback train_detector and the benchmarks call."""

    def __init__(self, label: str, stream=None, log_every: float = 0.1):
        self.label, self.stream = label, stream or sys.stderr
        self.tty = hasattr(self.stream, "isatty") and self.stream.isatty()
        self.log_every, self._next, self._bar = log_every, 0.0, None

    def __call__(self, it: int, total: int, loss: float | None = None):
        total = max(int(total), 1)
        if self.tty:
            from tqdm import tqdm

            if self._bar is None or self._bar.total != total:
                self.close()
                self._bar = tqdm(total=total, desc=self.label, file=self.stream, leave=True, dynamic_ncols=True)
            self._bar.n = min(int(it), total)
            if loss is not None:
                self._bar.set_postfix(loss=f"{loss:.3f}", refresh=False)
            self._bar.refresh()
            if it >= total:
                self.close()
            return
        frac = min(it / total, 1.0)
        if frac + 1e-9 >= self._next or it >= total:
            self.stream.write(
                f"{self.label}: {it}/{total} ({100 * frac:.0f} %)"
                + (f" loss {loss:.3f}" if loss is not None else "")
                + "\n"
            )
            self.stream.flush()
            self._next = (int(frac / self.log_every) + 1) * self.log_every

    def close(self):
        if self._bar is not None:
            self._bar.close()
            self._bar = None
