"""The console's guard (app/dashboard/routes.py): only the session's own page can act, only the
session's own host names are served, the token leaves the address bar, and no input makes a 500
or changes the session (issue: the console drives a robot)."""

import http.client
import json
import os
import threading

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.dashboard import Dashboard
from app.dashboard.console import ConsoleGaze, ConsoleTeacher
from app.dashboard.routes import CSRF_COOKIE, MAX_BODY, TOKEN_COOKIE, make_app
from app.dashboard.server import allowed_hosts
from gazeteach.geometry import Intrinsics

CHROMIUM = os.environ.get("GAZETEACH_CHROMIUM", "/usr/bin/chromium")
K = Intrinsics.from_fov(640, 480, 50.0)


class Clock:
    def now(self):
        return 1.0


def _console(**kw):
    teacher, gaze = ConsoleTeacher(), ConsoleGaze(Clock(), K)
    return Dashboard(console=(teacher, gaze), port=0, **kw), teacher, gaze


def _changed(teacher, gaze):
    """What an action can change: the gaze the tree reads, the answers it waits for."""
    return (gaze.clicks, len(gaze._buf), teacher._answer, teacher._name, teacher.finish, teacher.waiting_for)


class Http:
    """Raw HTTP to the served dashboard, with any headers (curl's view of it)."""

    def __init__(self, port):
        self.port = port

    def __call__(self, method, path, body=None, headers=None):
        c = http.client.HTTPConnection("127.0.0.1", self.port, timeout=10)
        try:
            c.request(method, path, body=body, headers=headers or {})
            r = c.getresponse()
            return r.status, dict(r.getheaders()), r.read()
        finally:
            c.close()


@pytest.fixture
def served():
    dash, teacher, gaze = _console()
    dash.start()
    try:
        yield dash, teacher, gaze, Http(dash.port)
    finally:
        dash.stop()


def _page_secret(http_):
    """The session's page: its secret, from the page and from the cookie it sets."""
    code, headers, raw = http_("GET", "/")
    assert code == 200
    cookie = headers["set-cookie"]
    assert cookie.startswith(f"{CSRF_COOKIE}=") and "samesite=strict" in cookie.lower() and "httponly" in cookie.lower()
    secret = cookie.split(";")[0].split("=", 1)[1]
    assert f'<meta name="gazeteach-csrf" content="{secret}">' in raw.decode()
    return secret


def test_the_issues_curl_lines_are_refused_and_change_nothing(served):
    dash, teacher, gaze, http_ = served
    before = _changed(teacher, gaze)
    own = f"http://127.0.0.1:{dash.port}"
    click = b'{"u": 300, "v": 250}'
    # curl -X POST -H "Content-Type: text/plain" -H "Origin: http://evil.example" --data ... /api/click
    code, _, raw = http_("POST", "/api/click", click, {"Content-Type": "text/plain", "Origin": "http://evil.example"})
    assert code == 403 and "evil.example" in json.loads(raw)["error"]
    # curl -H "Host: evil.example:8799" .../api/state (a DNS-rebinding page's read)
    code, _, raw = http_("GET", "/api/state", headers={"Host": f"evil.example:{dash.port}"})
    assert code == 400 and b"host" in raw.lower()
    # the same page's address, but each of the other proofs missing
    secret = _page_secret(http_)
    cookie = f"{CSRF_COOKIE}={secret}"
    full = {"Content-Type": "application/json", "Origin": own, "Cookie": cookie, "X-Gazeteach-CSRF": secret}
    for drop, want in (("Content-Type", 415), ("Origin", 403), ("Cookie", 403), ("X-Gazeteach-CSRF", 403)):
        h = {k: v for k, v in full.items() if k != drop}
        assert http_("POST", "/api/click", click, h)[0] == want, drop
    assert http_("POST", "/api/click", click, full | {"Content-Type": "text/plain"})[0] == 415
    assert http_("POST", "/api/click", click, full | {"X-Gazeteach-CSRF": secret[:-1] + "x"})[0] == 403
    assert http_("POST", "/api/click", click, full | {"Origin": "null"})[0] == 403
    assert http_("POST", "/api/click", click, full | {"Origin": f"http://127.0.0.1:{dash.port + 1}"})[0] == 403
    # a preflight is refused, and nothing says a foreign origin may read the answer
    code, headers, _ = http_(
        "OPTIONS", "/api/click", headers={"Origin": "http://evil.example", "Access-Control-Request-Method": "POST"}
    )
    assert code == 403 and not any(k.lower().startswith("access-control") for k in headers)
    assert _changed(teacher, gaze) == before and dash.streams == 0
    # with every proof, the click is the person's gaze; a Referer stands in for a missing Origin
    assert http_("POST", "/api/click", click, full)[0] == 200 and gaze.clicks == 1
    h = {k: v for k, v in full.items() if k != "Origin"} | {"Referer": own + "/"}
    assert http_("POST", "/api/click", click, h)[0] == 200 and gaze.clicks == 2
    assert http_("POST", "/api/click", click, h | {"Referer": "http://evil.example/"})[0] == 403 and gaze.clicks == 2


def test_a_body_over_the_limit_is_not_read_whole(served):
    dash, teacher, gaze, http_ = served
    secret = _page_secret(http_)
    own = f"http://127.0.0.1:{dash.port}"
    h = {
        "Content-Type": "application/json",
        "Origin": own,
        "Cookie": f"{CSRF_COOKIE}={secret}",
        "X-Gazeteach-CSRF": secret,
    }
    code, _, raw = http_("POST", "/api/name", b'{"name": "' + b"m" * (2 * MAX_BODY) + b'"}', h)
    assert code == 400 and "too large" in json.loads(raw)["error"]


def test_the_token_leaves_the_address_for_a_cookie():
    dash, teacher, gaze = _console(token="s3cret")
    dash.start()
    http_ = Http(dash.port)
    try:
        assert http_("GET", "/")[0] == 401
        assert http_("GET", "/api/layout")[0] == 401
        assert http_("GET", "/?token=wrong")[0] == 401
        assert http_("GET", "/api/layout?token=s3cret")[0] == 401  # the query serves only the first load
        code, headers, _ = http_("GET", "/?token=s3cret")
        assert code == 303 and headers["location"] == "/"  # the address bar drops it
        cookie = headers["set-cookie"]
        assert cookie.startswith(f"{TOKEN_COOKIE}=s3cret;") and "samesite=strict" in cookie.lower()
        assert "httponly" in cookie.lower()
        assert http_("GET", "/", headers={"Cookie": f"{TOKEN_COOKIE}=s3cret"})[0] == 200
        assert http_("GET", "/", headers={"Cookie": f"{TOKEN_COOKIE}=s3cre"})[0] == 401
        assert http_("GET", "/", headers={"X-Gazeteach-Token": "s3cret"})[0] == 200  # scripts
        # the token alone does not make an action: the page's proofs are still needed
        h = {
            "Content-Type": "application/json",
            "Origin": f"http://127.0.0.1:{dash.port}",
            "X-Gazeteach-Token": "s3cret",
        }
        assert http_("POST", "/api/click", b'{"u": 1, "v": 1}', h)[0] == 403 and gaze.clicks == 0
    finally:
        dash.stop()
    assert Dashboard(host="0.0.0.0", port=0, history={"layout": []}).token  # off the loopback: always a token
    assert "s3cret" not in Dashboard(host="127.0.0.1", port=0, history={"layout": []}).url()


def test_the_allowed_host_names():
    assert allowed_hosts("127.0.0.1") == allowed_hosts("::1") == ["127.0.0.1", "[::1]", "localhost"]
    assert allowed_hosts("192.168.3.7") == ["192.168.3.7"]
    wild = allowed_hosts("0.0.0.0")
    assert {"127.0.0.1", "localhost"} <= set(wild) and "0.0.0.0" not in wild
    import socket

    assert socket.gethostname().lower() in wild


# ------------------------------------------------------------------ fuzzing every action
json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(10**400), max_value=10**400)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(st.characters(codec=None, exclude_categories=()), max_size=300),
    lambda inner: st.lists(inner, max_size=5) | st.dictionaries(st.text(max_size=8), inner, max_size=5),
    max_leaves=20,
)
keys = st.sampled_from(["u", "v", "ok", "name", "x"])
bodies = st.one_of(
    st.dictionaries(keys, json_values, max_size=4).map(lambda d: json.dumps(d).encode()),  # NaN, Infinity too
    json_values.map(lambda v: json.dumps(v).encode()),
    st.binary(max_size=600),
    st.integers(0, 3).map(lambda k: b"[" * (10 ** (k + 1)) + b"]" * (10 ** (k + 1))),  # nested deep
    st.integers(MAX_BODY - 8, MAX_BODY + 8).map(lambda n: b'{"name": "' + b"a" * n + b'"}'),
)
CASES: dict[tuple, int] = {}


ACTIONS = [("/api/click", None), ("/api/finish", None), ("/api/name", None), ("/api/name", "name")] + [
    ("/api/confirm", w) for w in (None, "confirm", "moved", "select")
]  # each action in each state its answer depends on


@pytest.mark.parametrize("path,waiting", ACTIONS)
def test_no_body_makes_a_server_error_or_a_change_it_refuses(path, waiting):
    """Every console action, in every state the robot can wait in, under random JSON and bytes:
    an answer of 200 or a 4xx with a message, never a 500; a refused one changes nothing."""
    from starlette.testclient import TestClient

    dash, teacher, gaze = _console()
    base = "http://127.0.0.1:8765"
    client = TestClient(make_app(dash), base_url=base)
    page = client.get("/")
    secret = page.cookies[CSRF_COOKIE]
    headers = {"Content-Type": "application/json", "Origin": base, "X-Gazeteach-CSRF": secret}
    lock = threading.Lock()

    @settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
    @given(body=bodies)
    def one(body):
        with lock:
            teacher._answer = teacher._name = None
            teacher.finish = False
            teacher.waiting_for = waiting
            before = _changed(teacher, gaze)
            r = client.post(path, content=body, headers=headers)
            CASES[(path, waiting)] = CASES.get((path, waiting), 0) + 1
            assert r.status_code in (200, 400, 409), (r.status_code, body[:200])
            answer = r.json()
            if r.status_code != 200:
                assert isinstance(answer.get("error"), str) and answer["error"], answer
                assert _changed(teacher, gaze) == before, body[:200]

    one()
    assert CASES[(path, waiting)] >= 60  # hypothesis ran them all (no early stop)


@pytest.mark.slow
def test_a_foreign_page_in_a_real_browser_can_neither_act_nor_read(tmp_path):
    """Headless Chromium: the session's page is open (its cookie set), then a page from another
    origin (another port, another name) tries the cross-site POSTs a browser allows without a
    preflight, one that needs a preflight, and a DNS-rebinding read (its own name mapped to the
    loopback). All are refused; the session is unchanged."""
    if not os.path.exists(CHROMIUM):
        pytest.fail(f"no Chromium at {CHROMIUM}: run 'make setup' as root or point GAZETEACH_CHROMIUM at one")
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    from playwright.sync_api import sync_playwright

    dash, teacher, gaze = _console()
    dash.start()
    target = f"http://127.0.0.1:{dash.port}"
    evil_html = f"""<!doctype html><html><body>
<form id="f" method="post" action="{target}/api/click" enctype="text/plain" target="sink">
<input name='{{"u": 300, "v": 250, "x": "' value='"}}'></form><iframe name="sink"></iframe>
<script>
window.results = {{}};
async function attack() {{
  try {{ await fetch("{target}/api/click", {{method: "POST", mode: "no-cors", headers: {{"Content-Type": "text/plain"}},
         body: '{{"u": 300, "v": 250}}', credentials: "include"}}); window.results.simple = "sent"; }}
  catch (e) {{ window.results.simple = "blocked: " + e; }}
  try {{ const r = await fetch("{target}/api/click", {{method: "POST", headers: {{"Content-Type": "application/json"}},
         body: '{{"u": 300, "v": 250}}', credentials: "include"}}); window.results.preflight = "read " + r.status; }}
  catch (e) {{ window.results.preflight = "blocked: " + e; }}
  try {{ const r = await fetch("{target}/api/layout"); window.results.read = "read " + (await r.text()); }}
  catch (e) {{ window.results.read = "blocked: " + e; }}
  document.getElementById("f").submit();
  window.results.done = true;
}}
attack();
</script></body></html>"""

    class Evil(BaseHTTPRequestHandler):
        def do_GET(self):
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.end_headers()
            self.wfile.write(evil_html.encode())

        def log_message(self, *a):
            pass

    evil = ThreadingHTTPServer(("127.0.0.1", 0), Evil)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    before = _changed(teacher, gaze)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(
                executable_path=CHROMIUM,
                args=["--no-sandbox", "--host-resolver-rules=MAP evil.example 127.0.0.1"],
            )
            ctx = browser.new_context()
            own = ctx.new_page()
            own.goto(target + "/")  # the session's page: its SameSite=Strict cookie is set in this browser
            assert any(c["name"] == CSRF_COOKIE for c in ctx.cookies())
            page = ctx.new_page()
            page.goto(f"http://evil.example:{evil.server_address[1]}/")
            page.wait_for_function("window.results && window.results.done", timeout=20000)
            page.wait_for_timeout(1500)  # the form's POST lands in the iframe
            results = page.evaluate("window.results")
            assert results["preflight"].startswith("blocked") and results["read"].startswith("blocked"), results
            # the rebinding read: the attacker's name resolved to the loopback, asking the dashboard's port
            # for its page (which holds the session's secret)
            rebound = ctx.new_page()
            resp = rebound.goto(f"http://evil.example:{dash.port}/")
            assert resp.status == 400 and "host" in rebound.content().lower() and dash.csrf not in rebound.content()
            browser.close()
    finally:
        evil.shutdown()
        dash.stop()
    assert _changed(teacher, gaze) == before and gaze.clicks == 0


def test_a_page_that_never_reads_is_dropped_and_the_others_keep_their_events():
    """A stalled event-stream client (a frozen tab): nothing is queued for it, the server drops it
    once a send waits SEND_TIMEOUT_S, and a reading client meanwhile gets the newest states."""
    import socket
    import time

    class Busy(Dashboard):
        def state(self):
            return {"seq": self.seq, "pad": "x" * 200_000}  # 200 kB a state: the socket buffers fill in moments

    dash = Busy(history=None, port=0)
    dash.start()
    stop = threading.Event()

    def ticks():
        while not stop.is_set():
            dash.seq += 1
            time.sleep(0.02)

    threading.Thread(target=ticks, daemon=True).start()
    got = []

    def reader():
        c = http.client.HTTPConnection("127.0.0.1", dash.port, timeout=30)
        c.request("GET", "/events")
        r = c.getresponse()
        while not stop.is_set():
            line = r.fp.readline()
            if line.startswith(b"data:"):
                got.append(json.loads(line[5:])["seq"])

    stalled = socket.socket()
    stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    try:
        stalled.connect(("127.0.0.1", dash.port))
        stalled.sendall(f"GET /events HTTP/1.1\r\nHost: 127.0.0.1:{dash.port}\r\n\r\n".encode())
        threading.Thread(target=reader, daemon=True).start()
        t_end = time.monotonic() + 120
        while dash.streams < 2 and time.monotonic() < t_end:
            time.sleep(0.05)
        assert dash.streams == 2
        while dash.streams > 1 and time.monotonic() < t_end:  # the stalled one goes; the reader stays
            time.sleep(0.1)
        assert dash.streams == 1, "the stalled client was never dropped"
        n = len(got)
        while len(got) < n + 5 and time.monotonic() < t_end:
            time.sleep(0.05)
        assert len(got) >= n + 5 and got == sorted(got) and got[-1] - got[0] > len(got)  # it skipped ahead
    finally:
        stop.set()
        stalled.close()
        dash.stop()
