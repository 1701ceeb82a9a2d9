"""The benchmarks' printed tables: a metric per line, its target and whether it is met."""

from __future__ import annotations


def meets(v, tgt) -> bool:
    return v >= tgt[1] if tgt[0] == ">=" else v <= tgt[1]


def verdict(v, tgt) -> str:
    if not tgt or v is None:
        return ""
    return " ok" if meets(v, tgt) else " MISSED"


def target_text(tgt) -> str:
    return f"{tgt[0]}{tgt[1]:g}" if tgt else ""


def metric_lines(
    metrics: dict, targets: dict, width: int = 28, fmt: str = "9.3f", none_text: str = "not run"
) -> list[str]:
    n = int(fmt.split(".")[0])
    lines = [f"{'metric':{width}s} {'value':>{n}s}  {'target':>8s}"]
    for k, v in metrics.items():
        tgt = targets.get(k)
        shown = f"{none_text:>{n}s}" if v is None else format(v, fmt)
        lines.append(f"{k:{width}s} {shown}  {target_text(tgt):>8s}{verdict(v, tgt)}")
    return lines
