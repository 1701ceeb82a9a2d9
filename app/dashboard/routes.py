"""The dashboard's routes (starlette), and the guard in front of them.

The console drives a robot arm, so every request is hostile until checked (``Guard``, in this
order; the scheme is Jupyter Server's: token, XSRF, allowed hosts):
- **Host**: only the names the session serves on (the loopback's three names for a loopback bind;
  starlette's TrustedHostMiddleware). A DNS-rebinding page asks with its own name and is refused.
- **Token** (off the loopback, or when one is given): a cookie, or the ``X-Gazeteach-Token``
  header for scripts. The printed URL carries it once in its query; that first load is answered
  with the cookie and a redirect to the bare address, so the token leaves the address bar.
  Compared in constant time.
- **Actions** (every POST, on the loopback too): a JSON body (``Content-Type: application/json``,
  which a cross-site page can only send after a preflight, and preflights are refused), an
  ``Origin`` (or, without one, a ``Referer``) that is this dashboard's own address, and the
  session's secret twice: in the ``SameSite=Strict`` cookie the page was served with and in the
  ``X-Gazeteach-CSRF`` header the page's script adds (it reads it from the page, which no other
  origin can). Page input is then validated like any other input: clicks must be pixels of the
  shown image, answers booleans, names go through Get Class's validation.
"""

from __future__ import annotations

import json
import os
import secrets

from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.middleware.trustedhost import TrustedHostMiddleware
from starlette.requests import Request
from starlette.responses import JSONResponse, RedirectResponse, Response
from starlette.routing import Route

from .console import ConsoleInputError
from .listing import STATIC, blackboard_listing

MAX_BODY = 4096  # bytes: every console request is a few fields
MAX_STREAMS = 32  # event-stream clients at once (our choice: a lab's screens, not a broadcast)
SEND_TIMEOUT_S = 5.0  # an event-stream client that takes no data for this long is dropped
TOKEN_COOKIE, CSRF_COOKIE = "gazeteach_token", "gazeteach_csrf"
TOKEN_HEADER, CSRF_HEADER = "x-gazeteach-token", "x-gazeteach-csrf"


def _same(a, b) -> bool:
    return isinstance(a, str) and isinstance(b, str) and secrets.compare_digest(a.encode(), b.encode())


def _refuse(status: int, message: str) -> JSONResponse:
    return JSONResponse({"error": message}, status_code=status)


class Guard:
    """The token and the action checks (module docstring), as plain ASGI (no buffering of the
    event stream)."""

    def __init__(self, app, dash):
        self.app, self.dash = app, dash

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        answer = self.check(Request(scope))
        if answer is not None:
            return await answer(scope, receive, send)
        await self.app(scope, receive, send)

    def check(self, req: Request) -> Response | None:
        token = self.dash.token
        if token and not (_same(req.cookies.get(TOKEN_COOKIE), token) or _same(req.headers.get(TOKEN_HEADER), token)):
            if req.method == "GET" and req.url.path == "/" and _same(req.query_params.get("token"), token):
                r = RedirectResponse("/", status_code=303)  # the token leaves the address bar for a cookie
                r.set_cookie(TOKEN_COOKIE, token, httponly=True, samesite="strict")
                return r
            return _refuse(401, "missing or wrong token: open the URL the session printed at start-up")
        if req.method in ("GET", "HEAD"):
            return None
        if req.method == "OPTIONS":
            return _refuse(403, "cross-origin requests are refused: use the session's own page")
        own = f"http://{req.headers.get('host', '')}".lower()
        origin = req.headers.get("origin")
        if origin is not None:
            if origin.lower() != own:
                return _refuse(403, f"origin {origin[:80]!r} is not this dashboard ({own}); use the session's page")
        else:
            ref = req.headers.get("referer", "").lower()
            if not (ref == own or ref.startswith(own + "/")):
                return _refuse(403, "an action must come from the session's page (no Origin or Referer of it)")
        ctype = req.headers.get("content-type", "").split(";")[0].strip().lower()
        if ctype != "application/json":
            return _refuse(415, "an action's body must be JSON, sent as Content-Type: application/json")
        secret = self.dash.csrf
        if not (_same(req.cookies.get(CSRF_COOKIE), secret) and _same(req.headers.get(CSRF_HEADER), secret)):
            return _refuse(403, "missing or wrong session secret: reload the session's page and act from it")
        return None


def make_app(dash) -> Starlette:
    from sse_starlette.sse import EventSourceResponse

    with open(os.path.join(STATIC, "index.html"), encoding="utf-8") as fh:
        html = fh.read().replace(
            '<meta charset="utf-8">', f'<meta charset="utf-8">\n<meta name="gazeteach-csrf" content="{dash.csrf}">', 1
        )

    async def page(request):
        r = Response(html, media_type="text/html", headers={"Cache-Control": "no-store"})
        r.set_cookie(CSRF_COOKIE, dash.csrf, httponly=True, samesite="strict")
        return r

    async def layout(request):
        return JSONResponse(dash.layout())

    async def events(request):
        if dash.streams >= MAX_STREAMS:
            return _refuse(503, f"{MAX_STREAMS} pages are watching already; close one")
        return EventSourceResponse(dash.events(request), ping=15, send_timeout=SEND_TIMEOUT_S)

    async def state(request):
        return JSONResponse(json.loads(json.dumps(dash.state(), default=str)))

    async def blackboard(request):
        return JSONResponse(json.loads(json.dumps(blackboard_listing(), default=str)))

    async def body(request):
        return JSONResponse(dash.body() if dash.history is None else {"v": None})

    async def wrist(request):
        return JSONResponse(dash.wrist() if dash.history is None else {"v": None})

    async def image(request):
        which = request.path_params["which"]
        if which not in ("body", "wrist"):
            return JSONResponse({"error": "images: body.jpg or wrist.jpg"}, status_code=404)
        data = dash.jpeg(which) if dash.history is None else None
        if data is None:
            return JSONResponse({"error": "no image yet"}, status_code=404)
        return Response(data, media_type="image/jpeg", headers={"Cache-Control": "no-store"})

    async def summary(request):
        """A finished session's summary.png (the replay shows it)."""
        path = os.path.join(dash.history["dir"], "summary.png") if dash.history and dash.history.get("dir") else None
        if path is None or not os.path.exists(path):
            return JSONResponse(
                {"error": "no summary.png (a live session, or one that trained no detector)"}, status_code=404
            )
        with open(path, "rb") as fh:
            return Response(fh.read(), media_type="image/png")

    async def history(request):
        if dash.history is None:
            return JSONResponse({"error": "this is a live session; the history is its status.jsonl"}, status_code=404)
        return JSONResponse(dash.history)

    async def _json(request) -> dict:
        raw = b""
        async for chunk in request.stream():  # read no more than MAX_BODY, whatever Content-Length says
            raw += chunk
            if len(raw) > MAX_BODY:
                raise ConsoleInputError(f"request too large (over {MAX_BODY} bytes)")
        try:
            data = json.loads(raw or b"{}")
        except (ValueError, RecursionError):  # not JSON, not UTF-8, nested too deep
            raise ConsoleInputError("the request body is not JSON") from None
        if not isinstance(data, dict):
            raise ConsoleInputError("the request body must be a JSON object")
        return data

    def _console_action(fn):
        async def handler(request):
            if dash.console is None:
                return JSONResponse({"error": "the console is off: start the session with --console"}, status_code=409)
            try:
                data = await _json(request)
                return JSONResponse({"ok": True, **(fn(data) or {})})
            except ConsoleInputError as e:
                return JSONResponse({"error": str(e)}, status_code=400)

        return handler

    teacher = dash.console[0] if dash.console else None
    gaze = dash.console[1] if dash.console else None
    routes = [
        Route("/", page),
        Route("/api/layout", layout),
        Route("/api/state", state),
        Route("/api/blackboard", blackboard),
        Route("/api/body", body),
        Route("/api/wrist", wrist),
        Route("/api/history", history),
        Route("/summary.png", summary),
        Route("/img/{which:str}.jpg", image),
        Route("/events", events),
        Route("/api/click", _console_action(lambda d: gaze.click(d.get("u"), d.get("v"))), methods=["POST"]),
        Route("/api/confirm", _console_action(lambda d: teacher.answer(d.get("ok"))), methods=["POST"]),
        Route("/api/name", _console_action(lambda d: teacher.give_name(d.get("name"))), methods=["POST"]),
        Route("/api/finish", _console_action(lambda d: setattr(teacher, "finish", True)), methods=["POST"]),
    ]
    return Starlette(
        routes=routes,
        middleware=[
            Middleware(TrustedHostMiddleware, allowed_hosts=dash.allowed_hosts, www_redirect=False),
            Middleware(Guard, dash=dash),
        ],
    )
