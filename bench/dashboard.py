"""``gazeteach bench dashboard``: what the live page costs the tick loop.

The same sim session (the quick scenario, one object, no training) runs twice for the same
number of ticks, once without and once with the dashboard, a browser-like client attached (an
event-stream reader plus the page's polling of the camera overlays and the blackboard). Figures:
the hook's own time per tick (the only work the dashboard adds to a tick; the tick's status
snapshot it hands over is made for status.jsonl anyway, and is timed separately), the whole tick's
median with and without, the time to serialise one state on the server thread, and the events
the client received per second.
"""

from __future__ import annotations

import json
import tempfile
import threading
import time
import urllib.request

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.storage import atomic_write_json
from sim.scenario import load_scenario

TARGETS = {"tick_overhead_ms_p50": ("<=", 0.5)}


def _scenario():
    sc = load_scenario("quick")
    sc.teach = sc.teach[:1]
    return sc


def _run(ticks: int, dashboard: bool, root: str) -> dict:
    from app.session import build_session, finish_session, start_dashboard

    cfg = SessionConfig()
    cfg.tree.train = False
    h = build_session("sim", _scenario(), f"{root}/{'on' if dashboard else 'off'}", cfg, overwrite=True)
    hook_s, tick_s, snap_s = [], [], []
    dash = client = None
    stop = threading.Event()
    got = {"events": 0, "polls": 0}
    if dashboard:
        dash = start_dashboard(h, port=0)
        inner = dash.on_tick

        def timed(loop):
            t0 = time.perf_counter()
            inner(loop)
            hook_s.append(time.perf_counter() - t0)
            t0 = time.perf_counter()  # the tick's snapshot (made for status.jsonl anyway)
            loop.snapshot()
            snap_s.append(time.perf_counter() - t0)

        h.loop.on_tick = timed  # the session has no other hook (no progress line here)
        base = dash.url().rstrip("/")

        def read_events():
            with urllib.request.urlopen(base + "/events", timeout=30) as r:
                for line in r:
                    if stop.is_set():
                        return
                    if line.startswith(b"data:"):
                        json.loads(line[5:])
                        got["events"] += 1

        def poll():
            while not stop.is_set():
                for p in ("/api/body", "/api/wrist", "/api/blackboard"):
                    urllib.request.urlopen(base + p, timeout=30).read()
                got["polls"] += 1
                time.sleep(0.7)

        client = [threading.Thread(target=f, daemon=True) for f in (read_events, poll)]
        for c in client:
            c.start()
        time.sleep(0.5)
    t_start = time.perf_counter()
    for _ in range(ticks):
        t0 = time.perf_counter()
        h.loop.tick_once()
        tick_s.append(time.perf_counter() - t0)
        if h.tree.root.status.name in ("SUCCESS", "FAILURE"):
            break
    wall = time.perf_counter() - t_start
    out = {"ticks": len(tick_s), "tick_ms_p50": 1000 * float(np.median(tick_s)), "wall_s": wall}
    if dashboard:
        stop.set()
        out.update(
            snapshot_ms_p50=1000 * float(np.median(snap_s)),
            hook_ms_p50=1000 * float(np.median(hook_s)),
            hook_ms_p99=1000 * float(np.percentile(hook_s, 99)),
            serialise_ms_p50=1000 * float(np.median(dash.serialise_s)) if dash.serialise_s else float("nan"),
            events_per_s=got["events"] / wall,
            polls=got["polls"],
        )
        dash.stop()
    finish_session(h, h.tree.root.status, 0)
    return out


def run_bench(quick: bool = False) -> dict:
    ticks = 300 if quick else 1200
    root = tempfile.mkdtemp(prefix="gazeteach-bench-dashboard-")
    off = _run(ticks, False, root)
    on = _run(ticks, True, root)
    m = {
        "tick_overhead_ms_p50": on["hook_ms_p50"],
        "tick_overhead_ms_p99": on["hook_ms_p99"],
        "snapshot_ms_p50": on["snapshot_ms_p50"],
        "serialise_ms_p50": on["serialise_ms_p50"],
        "events_per_s": on["events_per_s"],
        "tick_ms_p50_off": off["tick_ms_p50"],
        "tick_ms_p50_on": on["tick_ms_p50"],
        "tick_ratio_on_off": on["tick_ms_p50"] / off["tick_ms_p50"],
        "ticks": on["ticks"],
    }
    return {"bench": "dashboard", "metrics": m, "quick": quick, "off": off, "on": on}


def main(args) -> int:
    out = run_bench(args.quick)
    from .table import metric_lines

    print("\n".join(metric_lines(out["metrics"], TARGETS, width=24, fmt="10.4f")))
    if args.json:
        atomic_write_json(args.json, out)
        print(f"json: {args.json}")
    return 0
