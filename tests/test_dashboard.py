"""Dashboard and operator console, in a real browser (Playwright + Debian's Chromium)
(issue: live tree dashboard and operator console)."""

import json
import os
import shutil
import threading
import time
import urllib.error
import urllib.request

import pytest
from py_trees.common import Status

from app.dashboard import Dashboard, load_history
from app.dashboard.console import ConsoleInputError, ConsoleTeacher
from app.session import build_session, finish_session, start_dashboard
from behaviours import PHASES
from gazeteach.config import SessionConfig

from conftest import scenario_from

CHROMIUM = os.environ.get("GAZETEACH_CHROMIUM", "/usr/bin/chromium")
ARTIFACTS = os.environ.get("GAZETEACH_ARTIFACTS", os.path.join(os.path.dirname(__file__), "..", "test-artifacts"))


def _session(tmp_path, console=True, **dash):
    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}])
    cfg = SessionConfig()
    cfg.tree.train = False
    # the sweep at the planned limits (record.speed_scale 0.4 by default): the page's session runs at
    # the real pace, and what these tests look at ends before Record does or does not depend on it
    cfg.record.speed_scale = 1.0
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    d = start_dashboard(h, port=0, console=console, **dash)
    stop = threading.Event()
    t = threading.Thread(target=lambda: h.loop.run(max_sim_s=900, should_stop=lambda loop: stop.is_set()), daemon=True)
    t.start()
    return h, d, stop, t


def _end(h, d, stop, t):
    stop.set()
    t.join(30)
    d.stop()
    finish_session(h, Status.INVALID, 0)


def _get(url, headers=None):
    return _get_req(urllib.request.Request(url, headers=headers or {}))


def _gaze_diagnosis(h) -> str:
    """What Track Gaze had when no box came (an intermittent failure, seen 3 times in ~12 runs): the
    clicks' stamps against its window, and the fixations its last samples give."""
    from gazeteach.gaze import DepthMeshScene, fixations_from_gaze

    leaf, gaze = h.leaf("Track Gaze"), h.backend.gaze
    batch = getattr(leaf, "_batch", None)
    lines = [
        f"now {h.backend.clock.now():.3f}, Track Gaze since {getattr(leaf, 't0', float('nan')):.3f}, "
        f"status {leaf.status}, feedback {leaf.feedback_message!r}",
        f"click stamps {getattr(gaze, 'stamps', None)}",
    ]
    if batch is not None and len(batch):
        cal = h.backend.calibration.headset_to_base()
        fx = fixations_from_gaze(batch, cal.T_base_headset, DepthMeshScene(leaf.frame), h.cfg.gaze)
        lines += [
            f"last mapped batch: {len(batch)} samples, t {batch.t.min():.3f}-{batch.t.max():.3f}",
            f"its fixations: {[(round(f.t_start, 3), round(f.t_end, 3), f.point is not None) for f in fx]}",
        ]
    else:
        lines.append("no batch was mapped")
    return "\n".join(lines)


@pytest.mark.slow
def test_teach_an_object_from_the_page_in_a_real_browser(tmp_path):
    if not os.path.exists(CHROMIUM):
        pytest.fail(
            f"no Chromium at {CHROMIUM}: run 'make setup' as root (it installs the Debian package chromium) "
            "or point GAZETEACH_CHROMIUM at one"
        )
    from playwright.sync_api import expect, sync_playwright

    h, d, stop, t = _session(tmp_path)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.goto(d.url())
            for name in PHASES:  # the nine phases, by name
                expect(page.locator(f'[data-phase="{name}"]')).to_have_count(1)
            # a status change: Track Gaze runs (it waits for the console's clicks)
            expect(page.locator('[data-phase="Track Gaze"][data-status="R"]')).to_have_count(1, timeout=30000)
            page.wait_for_function("document.getElementById('body').naturalWidth > 0", timeout=30000)
            from py_trees.blackboard import Blackboard

            frame = Blackboard.storage["/teach/gaze_frame"]
            x0, y0, x1, y1 = frame.extras["gt_boxes"]["mug"]  # where the mug is, to click on it
            bb = page.locator("#body").bounding_box()
            sx, sy = bb["width"] / frame.intrinsics.width, bb["height"] / frame.intrinsics.height
            for du, dv in ((0, 0), (4, -3), (-4, 3)):
                page.mouse.click(bb["x"] + ((x0 + x1) / 2 + du) * sx, bb["y"] + ((y0 + y1) / 2 + dv) * sy)
                time.sleep(0.3)
            expect(page.locator("#clicks")).to_have_text("3", timeout=10000)
            try:
                expect(page.locator("#confirm")).to_be_enabled(timeout=60000)
            except AssertionError as e:
                raise AssertionError(f"{e}\n{_gaze_diagnosis(h)}") from None
            page.click("#confirm")
            expect(page.locator("#name")).to_be_enabled(timeout=30000)
            page.fill("#name", "mug")
            page.click("#sendname")
            expect(page.locator('[data-phase="Record"][data-status="R"]')).to_have_count(1, timeout=120000)
            expect(page.locator('#tree [data-node="Record"][data-status="R"]')).to_have_count(1)
            os.makedirs(ARTIFACTS, exist_ok=True)
            page.wait_for_timeout(1500)
            page.screenshot(path=os.path.join(ARTIFACTS, "dashboard.png"), full_page=True)
            page.click("#finish")  # no more objects after this one: the session ends
            expect(page.locator("#consoleerr")).to_have_text("")
            t.join(600)  # Record and Label at the real pace, then "No More Objects"
            browser.close()
        assert not t.is_alive() and h.tree.root.status == Status.SUCCESS
        res = h.results()[0]
        assert res["outcome"] == "SUCCESS" and res["frames"] > 0, res
        assert res["phases"]["Get Class"] == "SUCCESS" and res["phases"]["Await Confirm"] == "SUCCESS"
    finally:
        _end(h, d, stop, t)
    assert os.path.getsize(os.path.join(ARTIFACTS, "dashboard.png")) > 10000


@pytest.mark.slow
def test_the_dashboard_shows_the_move_it_closer_branch_running(tmp_path):
    """The unreachable scenario: the page's tree opens the recovery branch while it runs."""
    if not os.path.exists(CHROMIUM):
        pytest.fail(f"no Chromium at {CHROMIUM}: run 'make setup' as root or point GAZETEACH_CHROMIUM at one")
    from playwright.sync_api import expect, sync_playwright

    sc = scenario_from(
        "quick",
        teach=[{"object": "mug", "name": "mug", "move_to": [0.45, 0.1]}],
        objects=[{"name": "mug", "class": "mug", "instance": 0, "xy": [0.92, 0.0]}],
        distractors=[],
    )
    cfg = SessionConfig()
    cfg.tree.train = False
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    h.truth.person.cfg.reaction_s = 3.0  # the person takes 6 s to move it: time to look
    d = start_dashboard(h, port=0)
    h.loop.realtime = True  # the simulation at the wall clock's pace, as a person sees it
    stop = threading.Event()
    t = threading.Thread(target=lambda: h.loop.run(max_sim_s=900, should_stop=lambda loop: stop.is_set()), daemon=True)
    t.start()
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 1400, "height": 1200})
            page.goto(d.url())
            expect(page.locator('#tree [data-node="Teaching Session"]')).to_have_count(1, timeout=30000)
            expect(page.locator('#tree [data-node="Move It Closer"][data-status="R"]')).to_have_count(1, timeout=120000)
            expect(page.locator('#tree [data-node="Await Moved"][data-status="R"]')).to_have_count(1)
            expect(page.locator('#tree [data-node="Until Reachable"][data-status="R"]')).to_have_count(1)
            os.makedirs(ARTIFACTS, exist_ok=True)
            page.screenshot(path=os.path.join(ARTIFACTS, "dashboard-move-closer.png"), full_page=True)
            # like py_trees' viewers: each node's kind by its symbol, the running branch open, the
            # finished ones folded (Locate failed in Plan Arc: its children are not drawn until clicked)
            kinds = {"Until Reachable": "(R)", "Move It Closer": "{-}", "Unreachable?": "(?)", "Move Timeout": "(T)"}
            for name, kind in kinds.items():
                expect(page.locator(f'#tree [data-node="{name}"][data-kind="{kind}"]')).to_have_count(1)
            expect(page.locator('#tree [data-node="Locate"][data-open="false"]')).to_have_count(1)
            expect(page.locator('#tree [data-node="Plan Arc"]')).to_have_count(0)
            page.click('#tree [data-node="Locate"]')
            expect(page.locator('#tree [data-node="Locate"][data-open="true"]')).to_have_count(1)
            expect(page.locator('#tree [data-node="Plan Arc"][data-status="F"]')).to_have_count(1)
            # the scrub bar: back to the first tick the page saw, before Move It Closer ran
            page.locator("#scrub").fill("0")
            page.locator("#scrub").dispatch_event("input")
            expect(page.locator('#tree [data-node="Move It Closer"][data-status="R"]')).to_have_count(0)
            expect(page.locator("#scrubinfo")).to_contain_text("ticks ago")
            page.click("#live")
            expect(page.locator("#scrubinfo")).to_have_text("live")
            expect(page.locator('#tree [data-node="Record"][data-status="R"]')).to_have_count(1, timeout=120000)
            browser.close()
        assert h.results()[0]["phases"]["Plan Arc"] == "SUCCESS" and h.results()[0]["attempts"]["Get Class"] == 1
    finally:
        _end(h, d, stop, t)


# a taken port is said by the dashboard, not by uvicorn's thread dying with a traceback
@pytest.mark.filterwarnings("error::pytest.PytestUnhandledThreadExceptionWarning")
def test_a_taken_port_is_replaced_by_a_free_one():
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        taken = busy.getsockname()[1]
        d = Dashboard(host="127.0.0.1", port=taken, history={"layout": []}).start(any_port_if_taken=True)
        try:
            assert d.taken_port == taken and d.port not in (0, taken)
            assert _get(f"http://127.0.0.1:{d.port}/api/layout")[0] == 200
        finally:
            d.stop()
        with pytest.raises(RuntimeError, match=f"could not listen on 127.0.0.1:{taken} .*port in use"):
            Dashboard(host="127.0.0.1", port=taken, history={"layout": []}).start()


@pytest.mark.slow
def test_console_input_is_validated(tmp_path):
    h, d, stop, t = _session(tmp_path)
    try:
        base = d.url().rstrip("/")
        with urllib.request.urlopen(base + "/", timeout=10) as r:  # the page: its secret
            secret = r.headers["set-cookie"].split(";")[0].split("=", 1)[1]

        def post(path, body):
            req = urllib.request.Request(
                base + path,
                data=body if isinstance(body, bytes) else json.dumps(body).encode(),
                headers={
                    "Content-Type": "application/json",
                    "Origin": base,
                    "Cookie": f"gazeteach_csrf={secret}",
                    "X-Gazeteach-CSRF": secret,
                },
            )
            code, raw = _get_req(req)
            return code, json.loads(raw)

        assert post("/api/click", {"u": "x", "v": 3})[0] == 400
        assert post("/api/click", {"u": -1, "v": 3})[1]["error"].startswith("pixel")
        assert post("/api/click", b"not json")[0] == 400
        assert post("/api/click", b"x" * 10000)[0] == 400
        assert "no box" in post("/api/confirm", {"ok": True})[1]["error"]
        assert "not asking" in post("/api/name", {"name": "mug"})[1]["error"]
    finally:
        _end(h, d, stop, t)
    c = ConsoleTeacher()
    c.request_class_name("name?")
    for bad in (3, None, "x" * 201):
        with pytest.raises(ConsoleInputError):
            c.give_name(bad)
    c.give_name("  Coffee Mug ")  # cleaned up by Get Class's validation, not here
    assert c.class_name() == "  Coffee Mug "
    c.show_box(None)
    with pytest.raises(ConsoleInputError):
        c.answer("yes")


def _get_req(req):
    try:
        with urllib.request.urlopen(req, timeout=10) as r:
            return r.status, r.read()
    except urllib.error.HTTPError as e:
        return e.code, e.read()


@pytest.mark.slow
def test_replay_serves_the_status_log_of_a_finished_session(tmp_path):
    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}])
    h = build_session("sim", sc, str(tmp_path / "s"), SessionConfig().set_from_strings(["tree.train=false"]))
    for _ in range(20):
        h.loop.tick_once()
    finish_session(h, Status.INVALID, 0)
    path = os.path.join(h.store.root, "status.jsonl")
    with open(path, "a") as fh:
        fh.write('{"tick": 99999, "s": "SS')  # a line cut short by a crash
    hist = load_history(h.store.root)
    assert hist["layout"] and len(hist["ticks"]) == 20 and all("s" in x for x in hist["ticks"])
    dash = Dashboard(history=hist, port=0).start()
    try:
        code, raw = _get(f"http://127.0.0.1:{dash.port}/api/history")
        assert code == 200 and len(json.loads(raw)["ticks"]) == len(hist["ticks"])
        assert _get(f"http://127.0.0.1:{dash.port}/api/layout")[0] == 200
    finally:
        dash.stop()
    with pytest.raises(FileNotFoundError):
        load_history(str(tmp_path / "nothing"))
    shutil.rmtree(tmp_path / "s", ignore_errors=True)


@pytest.mark.slow
def test_a_lockstep_session_keeps_the_page_live_while_the_world_waits_for_training(tmp_path, monkeypatch):
    """tree.lockstep (the default): no tick while Train works, yet the page's training status moves
    on. The training is scripted: each of its statuses waits until the page has been refreshed with
    it, so what the page shows does not depend on how fast the machine is."""
    import behaviours.train

    refreshed, seen = threading.Event(), []

    def scripted_training(job, *args, **kwargs):
        for k in range(1, 4):
            job.status = f"epoch {k}/3"
            refreshed.clear()
            assert refreshed.wait(60), "the lockstep wait never refreshed the page"
        raise RuntimeError("scripted training: no model")  # Defer Training, the session goes on

    monkeypatch.setattr(behaviours.train, "train_after_object", scripted_training)
    sc = scenario_from("quick", teach=[{"object": "mug", "name": "mug"}])
    cfg = SessionConfig()
    cfg.learn.mode = "sequential"  # Train in the dialogue (the learner beside it: tests/test_learn_tree.py)
    h = build_session("sim", sc, str(tmp_path / "s"), cfg)
    assert h.loop.lockstep
    d = start_dashboard(h, port=0)
    inner = h.loop.on_wait

    def on_wait(loop):
        inner(loop)  # the dashboard's own refresh first
        s = d.state()
        if s.get("tip") == "Train" and s.get("train"):
            seen.append((s["tick"], s["train"]["status"]))
            refreshed.set()

    h.loop.on_wait = on_wait
    try:
        h.loop.run(max_sim_s=900)
        assert len({t for t, _ in seen}) == 1, seen  # one tick: the world waited
        assert {st for _, st in seen} == {"epoch 1/3", "epoch 2/3", "epoch 3/3"}, seen  # the page moved on
        r = h.results()[0]
        assert r["phases"]["Train"] == "FAILURE" and "scripted training" in r["train_failure"]["message"]
    finally:
        d.stop()
        finish_session(h, Status.INVALID, 0)


def test_quick_console_clicks_are_one_fixation_each():
    """Three clicks faster than a fixation lasts, at whatever sim time and wherever on the image: three
    fixations. Their gaps were exactly the fixation filter's 0.1 s break, so float rounding joined
    off-centre clicks at about one start time in five (the browser test's intermittent failure);
    they are 0.15 s now."""
    import numpy as np

    from app.dashboard.console import ConsoleGaze
    from gazeteach.config import GazeConfig
    from gazeteach.gaze import detect_fixations, merge_fixations
    from gazeteach.geometry import Intrinsics

    cfg, K = GazeConfig(), Intrinsics.from_fov(640, 480, 50.0)

    class Clock:
        t = 0.0

        def now(self):
            return self.t

    for u0, v0 in ((320, 240), (420, 300), (200, 150)):  # off-centre failed 62 of 301 times with 0.1 s gaps
        for t0 in np.linspace(0.0, 60.0, 301):
            clock = Clock()
            clock.t = float(t0)
            g = ConsoleGaze(clock, K)
            for du, dv in ((0, 0), (4, -3), (-4, 3)):
                g.click(u0 + du, v0 + dv)
            b = g.read()
            ranges = detect_fixations(b.t, b.direction, b.valid, cfg.idt_dispersion_deg, cfg.idt_min_duration_s)
            assert len(merge_fixations(ranges, b.t, b.direction, cfg.merge_gap_s, cfg.merge_deg)) == 3, (u0, v0, t0)
