"""``gazeteach bench dashboard``: what the live page costs the tick loop.

The same sim session (the quick scenario, one object, no training) runs twice for the same
number of ticks, once without and once with the dashboard, a browser-like client attached (an
event-stream reader plus the page's polling of the camera overlays and the blackboard). Figures:
the hook's own time per tick (the only work the dashboard adds to a tick; the tick's status
snapshot it hands over is made for status.jsonl anyway, and is timed separately), the whole tick's
median with and without, the time to serialise one state on the server thread, and the events
the client received per second.

``--load``: one console session (the page is the person, the real-time pace) while the tree waits in
Track Gaze, watched in three stretches by 0, 1 and 20 event-stream clients, the last with one more
that connects and never reads. The clients are threads of another process, as browsers are. Every
4 s a click (with the page's proofs, on a pixel with no depth, so the tree keeps waiting for a
fixation on the scene) goes to the console. Per stretch: the dashboard hook's time per tick (the
only work the page adds to a tick) and the whole tick's work (p50 / p99: the server thread competes
for the interpreter), the click's answer time and the ticks from its sending to Track Gaze reading
its samples, and events per client per second; over the 20-client stretch, the process's resident
memory from its 10th second to its end, and when the stalled client was dropped.
"""

from __future__ import annotations

import json
import shutil
import tempfile
import threading
import time
import urllib.request

import numpy as np

from gazeteach.config import SessionConfig
from gazeteach.memory import rss_mb
from gazeteach.storage import atomic_write_json
from sim.scenario import load_scenario

TARGETS = {"tick_overhead_ms_p50": ("<=", 0.5)}
ROUNDS_3D = 8  # rounds of off, on, on, off (32 sessions, about 4 minutes): 3 gave 1.03-1.13 on one code (measured)
SCENE3D_TARGETS = {"tick_overhead_ms_p99": ("<=", 0.5), "wall_ratio_on_off": ("<=", 1.03)}
LOAD_TARGETS = {
    "tick_overhead_ms_p99_20": ("<=", 0.5),
    "click_to_leaf_ticks_max": ("<=", 2.0),
    "rss_growth_20": ("<=", 0.10),
}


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
    try:
        off = _run(ticks, False, root)
        on = _run(ticks, True, root)
    finally:  # the sessions' files: what the bench prints is measured, nothing is kept
        shutil.rmtree(root, ignore_errors=True)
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


def _watchers(port: int, n: int, stalled: bool, stop, counts):
    """Another process's ``n`` event-stream readers (and one that never reads): each counts its events."""
    import http.client
    import socket

    def read(k):
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
        c.request("GET", "/events")
        r = c.getresponse()
        while not stop.is_set():
            line = r.fp.readline()
            if not line:
                return
            if line.startswith(b"data:"):
                json.loads(line[5:])
                counts[k] += 1

    threads = [threading.Thread(target=read, args=(k,), daemon=True) for k in range(n)]
    for t in threads:
        t.start()
    sock = None
    if stalled:  # a browser tab frozen in the background: it connects, then takes nothing
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        sock.connect(("127.0.0.1", port))
        sock.sendall(f"GET /events HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\n\r\n".encode())
    stop.wait()
    if sock is not None:
        sock.close()


def run_load(quick: bool = False) -> dict:
    import http.client
    import multiprocessing

    from app.session import build_session, finish_session, start_dashboard

    stretches = [(0, False, 10.0 if quick else 30.0), (1, False, 10.0 if quick else 30.0)]
    stretches.append((20, True, 30.0 if quick else 240.0))
    root = tempfile.mkdtemp(prefix="gazeteach-bench-dashboard-load-")
    cfg = SessionConfig()
    cfg.tree.train = False
    h = build_session("sim", _scenario(), f"{root}/load", cfg, overwrite=True)
    dash = start_dashboard(h, port=0, console=True)
    gaze, loop = dash.console[1], h.loop
    frame = h.backend.body_camera.capture()
    rows, cols = np.nonzero(frame.depth <= 0)
    if not len(rows):
        raise RuntimeError("the body camera sees depth everywhere: no pixel to click that keeps Track Gaze waiting")
    u, v = float(cols[0]) + 0.5, float(rows[0]) + 0.5  # no depth there: a fixation with no point on the scene

    rec = {"hook": [], "work": [], "tick": []}
    inner_hook, inner_step = loop.on_tick, loop.backend.step
    t_tick = [0.0]

    def hook(lp):
        t0 = time.perf_counter()
        inner_hook(lp)
        rec["hook"].append((lp.ticks, time.perf_counter() - t0))

    def step(dt):
        inner_step(dt)
        rec["work"].append((loop.ticks, time.perf_counter() - t_tick[0]))

    tree_tick = loop.tree.tick

    def timed_tree_tick(*a, **k):
        t_tick[0] = time.perf_counter()
        return tree_tick(*a, **k)

    loop.on_tick, loop.backend.step, loop.tree.tick = hook, step, timed_tree_tick
    reads = []  # (tick, first and last sample time) of every batch Track Gaze read
    inner_read = gaze.read

    def read():
        b = inner_read()
        if len(b):
            reads.append((loop.ticks, float(b.t.min()), float(b.t.max())))
        return b

    gaze.read = read
    stop_session = threading.Event()
    runner = threading.Thread(target=lambda: loop.run(should_stop=lambda lp: stop_session.is_set()), daemon=True)
    runner.start()
    t_warm = time.monotonic() + 60.0
    while loop.ticks < 30 and time.monotonic() < t_warm:  # the first ticks (the first frame, imports) are not load
        time.sleep(0.1)
    own = f"http://127.0.0.1:{dash.port}"
    c = http.client.HTTPConnection("127.0.0.1", dash.port, timeout=10)
    c.request("GET", "/")
    resp = c.getresponse()
    resp.read()
    c.close()
    secret = resp.getheader("set-cookie").split(";")[0].split("=", 1)[1]
    proofs = {
        "Content-Type": "application/json",
        "Origin": own,
        "Cookie": f"gazeteach_csrf={secret}",
        "X-Gazeteach-CSRF": secret,
    }
    ctx = multiprocessing.get_context("spawn")
    out, clicks, rss = [], [], []
    try:
        for n, stalled, seconds in stretches:
            stop, counts = ctx.Event(), ctx.Array("l", max(n, 1))
            proc = ctx.Process(target=_watchers, args=(dash.port, n, stalled, stop, counts), daemon=True)
            proc.start()
            time.sleep(2.0)  # the clients connect
            tick0, t0, dropped, next_click = loop.ticks, time.monotonic(), None, time.monotonic()
            mine, ev0 = [], list(counts)
            while time.monotonic() - t0 < seconds:
                now = time.monotonic()
                if stalled and dropped is None and dash.streams <= n:
                    dropped = now - t0
                if now >= next_click:
                    tc, sent_tick = time.perf_counter(), loop.ticks
                    c = http.client.HTTPConnection("127.0.0.1", dash.port, timeout=10)  # a click, a connection
                    c.request("POST", "/api/click", body=json.dumps({"u": u, "v": v}), headers=proofs)
                    r = c.getresponse()
                    answer = json.loads(r.read())
                    c.close()
                    if r.status != 200:
                        raise RuntimeError(f"the console refused the bench's click: {answer}")
                    mine.append({"sent_tick": sent_tick, "t": answer["t"], "ms": 1000 * (time.perf_counter() - tc)})
                    next_click = now + 4.0
                rss.append((n, now - t0, rss_mb()))
                time.sleep(0.25)
            tick1, events = loop.ticks, [a - b for a, b in zip(counts, ev0)]
            stop.set()
            proc.join(10)
            time.sleep(1.0)  # the last click read
            for m in mine:
                seen = next((k for k, lo, hi in reads if lo <= m["t"] <= hi), None)
                m["to_leaf_ticks"] = None if seen is None else seen - m["sent_tick"]
            clicks += mine
            hk = [x for k, x in rec["hook"] if tick0 <= k < tick1]
            wk = [x for k, x in rec["work"] if tick0 <= k < tick1]
            lat = [m["to_leaf_ticks"] for m in mine]
            mem = [r for k, t, r in rss if k == n and t >= 10.0]
            out.append(
                {
                    "clients": n,
                    "stalled": stalled,
                    "seconds": seconds,
                    "ticks": tick1 - tick0,
                    "hook_ms_p50": 1000 * float(np.median(hk)),
                    "hook_ms_p99": 1000 * float(np.percentile(hk, 99)),
                    "tick_work_ms_p50": 1000 * float(np.median(wk)),
                    "tick_work_ms_p99": 1000 * float(np.percentile(wk, 99)),
                    "click_ms_max": max(m["ms"] for m in mine),
                    "click_to_leaf_ticks": lat,
                    "events_per_client_s": (float(np.mean(events[:n])) / seconds) if n else 0.0,
                    "stalled_dropped_after_s": dropped,
                    "rss_mb_first": mem[0] if mem else None,
                    "rss_mb_last": mem[-1] if mem else None,
                    "rss_mb_max": max(mem) if mem else None,
                    "tip_at_end": (loop.last_snapshot or {}).get("tip"),
                }
            )
    finally:
        stop_session.set()
        runner.join(30)
        dash.stop()
        finish_session(h, h.tree.root.status, 0)
        shutil.rmtree(root, ignore_errors=True)
    last = out[-1]
    lat = [x for s in out for x in s["click_to_leaf_ticks"]]
    m = {
        "tick_overhead_ms_p99_0": out[0]["hook_ms_p99"],
        "tick_overhead_ms_p99_1": out[1]["hook_ms_p99"],
        "tick_overhead_ms_p99_20": last["hook_ms_p99"],
        "tick_work_ms_p99_0": out[0]["tick_work_ms_p99"],
        "tick_work_ms_p99_20": last["tick_work_ms_p99"],
        "tick_work_ratio_p50_20_0": last["tick_work_ms_p50"] / out[0]["tick_work_ms_p50"],
        "click_ms_max": max(s["click_ms_max"] for s in out),
        "click_to_leaf_ticks_max": float("inf") if any(x is None for x in lat) else float(max(lat)),
        "events_per_client_s_20": last["events_per_client_s"],
        "stalled_dropped_after_s": last["stalled_dropped_after_s"]
        if last["stalled_dropped_after_s"] is not None
        else float("nan"),
        "rss_growth_20": last["rss_mb_last"] / last["rss_mb_first"] - 1.0,
        "rss_mb_max_20": last["rss_mb_max"],
    }
    return {"bench": "dashboard", "load": True, "metrics": m, "quick": quick, "stretches": out, "clicks": clicks}


def _session_3d(on: bool, root: str, k: int, whole: bool = False) -> dict:
    """One session with or without the 3D recording (app/scene3d.py, served live: a gRPC sink, no
    viewer attached): the quick scenario's first object without training, or (``whole``) the
    quick scenario as ``gazeteach teach --scenario quick`` runs it, both objects and their
    trainings beside the dialogue. Rerun is imported by then (run_scene3d): its import is timed
    apart."""
    from app.session import build_session, finish_session, start_scene3d

    cfg = SessionConfig()
    cfg.tree.train = whole
    t0 = time.perf_counter()
    sc = load_scenario("quick") if whole else _scenario()
    out_dir = f"{root}/{'on' if on else 'off'}{k}"
    h = build_session("sim", sc, out_dir, cfg, overwrite=True)
    hook_s = []
    if on:
        before = h.loop.on_tick
        t = time.perf_counter()
        scene = start_scene3d(h, live=True, grpc_port=0, web_port=0)
        start_s = time.perf_counter() - t

        def timed(loop):
            t = time.perf_counter()
            scene.on_tick(loop)
            hook_s.append(time.perf_counter() - t)

        h.loop.on_tick = timed if before is None else (lambda loop: (before(loop), timed(loop)))
    max_sim_s = 3600 if whole else 900
    final = h.loop.run(max_sim_s=max_sim_s)
    t_tree = time.perf_counter() - t0
    t = time.perf_counter()
    report = finish_session(h, final, 0)  # with the 3D view: its queue drained, the file closed
    finish_s = time.perf_counter() - t
    out = {
        "final": final.name,
        "ticks": h.loop.ticks,
        "tree_s": t_tree,
        "finish_s": finish_s,
        "wall_s": time.perf_counter() - t0,
    }
    if on:
        out.update(
            start_s=start_s,
            hook_ms_p50=1000 * float(np.median(hook_s)),
            hook_ms_p99=1000 * float(np.percentile(hook_s, 99)),
            bytes=report["scene3d"]["bytes"],
            thread_cpu_s=report["scene3d"]["thread_cpu_s"],
            recorder_cpu_s=report["scene3d"]["recorder_cpu_s"],
            recorder_peak_rss_mb=report["scene3d"]["recorder_peak_rss_mb"],
            spool_bytes=report["scene3d"]["spool_bytes"],
            objects=len(report.get("objects") or []) or 1,
            errors=report["scene3d"]["errors"],
        )
    shutil.rmtree(out_dir, ignore_errors=True)  # 0.1-0.3 GB a session (its frames): nothing is kept
    return out


def run_scene3d(quick: bool = False, rounds: int | None = None, whole: bool = False) -> dict:
    """The 3D recording's cost: whole sessions off and on in the order off-on-on-off (repeated:
    the machine's drift falls on both), the hook's time per tick, the sessions' median wall times and
    their ratio, the file's size. ``wall_ratio_on_off`` is the median over the rounds of each round's
    two on sessions against its two off ones: a 7 s session's wall spreads 10 % here between
    minutes, and a round's four sessions share their minute. Rerun's import is timed once, before
    them (a process pays it once)."""
    t = time.perf_counter()
    import rerun  # noqa: F401

    import_s = time.perf_counter() - t
    root = tempfile.mkdtemp(prefix="gazeteach-bench-scene3d-")
    # a process's first session is its slowest (imports, caches, allocator): run one untimed, so the
    # first round's off sessions are not the slower for it
    warm_s = _session_3d(False, root, -1, whole)["wall_s"]
    runs = {"off": [], "on": []}
    per_round = []
    for _ in range(1 if quick else (rounds or ROUNDS_3D)):
        walls = {False: 0.0, True: 0.0}
        for on in (False, True, True, False):
            r = _session_3d(on, root, len(runs["on" if on else "off"]), whole)
            runs["on" if on else "off"].append(r)
            walls[on] += r["wall_s"]
        per_round.append(walls[True] / walls[False])
    shutil.rmtree(root, ignore_errors=True)
    off_w = float(np.median([r["wall_s"] for r in runs["off"]]))
    on_w = float(np.median([r["wall_s"] for r in runs["on"]]))
    last = runs["on"][-1]
    m = {
        "tick_overhead_ms_p50": float(np.median([r["hook_ms_p50"] for r in runs["on"]])),
        "tick_overhead_ms_p99": float(max(r["hook_ms_p99"] for r in runs["on"])),
        "wall_s_off": off_w,
        "wall_s_on": on_w,
        "wall_ratio_on_off": float(np.median(per_round)),
        "wall_ratio_rounds_min": float(min(per_round)),
        "wall_ratio_rounds_max": float(max(per_round)),
        "wall_ratio_of_medians": on_w / off_w,
        # the feeding thread's CPU against the off sessions' wall: the share of the interpreter the
        # tick loop runs in that it takes (bench/README); the recorder process's (all its threads,
        # Rerun's own included) runs beside, on the other core
        "thread_cpu_s": float(np.median([r["thread_cpu_s"] for r in runs["on"]])),
        "thread_cpu_share": float(np.median([r["thread_cpu_s"] for r in runs["on"]])) / off_w,
        "recorder_cpu_s": float(np.median([r["recorder_cpu_s"] for r in runs["on"]])),
        "recorder_peak_rss_mb": float(max(r["recorder_peak_rss_mb"] for r in runs["on"])),
        "warmup_s": warm_s,
        "rerun_import_s": import_s,
        "ticks_off": float(runs["off"][-1]["ticks"]),
        "ticks_on": float(last["ticks"]),
        "recording_mb": last["bytes"] / 1e6,
        "recording_mb_per_object": last["bytes"] / 1e6 / last["objects"],
        # the spool the session wrote for the recorder, on disk until the file was closed
        "spool_mb_per_object": last["spool_bytes"] / 1e6 / last["objects"],
    }
    return {
        "bench": "dashboard-3d",
        "metrics": m,
        "quick": quick,
        "whole": whole,
        "runs": runs,
        "round_ratios": per_round,
    }


def main(args) -> int:
    from .table import metric_lines

    if getattr(args, "view3d", False):
        out = run_scene3d(args.quick, getattr(args, "rounds", None), getattr(args, "whole", False))
        for name, rs in out["runs"].items():
            for r in rs:
                extra = f", 3D start {r['start_s']:.2f} s" if "start_s" in r else ""
                print(f"3D {name:3s}: {r['final']} {r['ticks']} ticks, wall {r['wall_s']:.2f} s{extra}")
        print("\n".join(metric_lines(out["metrics"], SCENE3D_TARGETS, width=26, fmt="10.4f")))
        if args.json:
            atomic_write_json(args.json, out)
            print(f"json: {args.json}")
        return 0

    if getattr(args, "load", False):
        out = run_load(args.quick)
        for s in out["stretches"]:
            print(
                f"{s['clients']:3d} clients{' + 1 stalled' if s['stalled'] else '':12s} {s['ticks']:5d} ticks  "
                f"hook p50/p99 {s['hook_ms_p50']:.3f}/{s['hook_ms_p99']:.3f} ms  tick work p50/p99 "
                f"{s['tick_work_ms_p50']:.2f}/{s['tick_work_ms_p99']:.2f} ms  click->leaf {s['click_to_leaf_ticks']} "
                f"ticks  {s['events_per_client_s']:.1f} events/client/s  tip {s['tip_at_end']}"
            )
        print("\n".join(metric_lines(out["metrics"], LOAD_TARGETS, width=26, fmt="10.4f")))
        if args.json:
            atomic_write_json(args.json, out)
            print(f"json: {args.json}")
        return 0
    out = run_bench(args.quick)

    print("\n".join(metric_lines(out["metrics"], TARGETS, width=24, fmt="10.4f")))
    if args.json:
        atomic_write_json(args.json, out)
        print(f"json: {args.json}")
    return 0
