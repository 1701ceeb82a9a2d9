"""The dashboard's routes (starlette). Page input is validated like any other input: clicks must
be pixels of the shown image, answers booleans, names go through Get Class's validation."""

from __future__ import annotations

import json
import os

from starlette.applications import Starlette
from starlette.middleware import Middleware
from starlette.middleware.base import BaseHTTPMiddleware
from starlette.responses import FileResponse, JSONResponse, Response
from starlette.routing import Route

from .console import ConsoleInputError
from .server import STATIC, blackboard_listing

MAX_BODY = 4096  # bytes: every console request is a few fields


class TokenCheck(BaseHTTPMiddleware):
    def __init__(self, app, token):
        super().__init__(app)
        self.token = token

    async def dispatch(self, request, call_next):
        if self.token:
            given = request.query_params.get("token") or request.headers.get("x-gazeteach-token")
            if given != self.token:
                return JSONResponse(
                    {"error": "missing or wrong token: open the URL the session printed at start-up"}, status_code=401
                )
        return await call_next(request)


def make_app(dash) -> Starlette:
    from sse_starlette.sse import EventSourceResponse

    async def page(request):
        return FileResponse(os.path.join(STATIC, "index.html"), headers={"Cache-Control": "no-store"})

    async def layout(request):
        return JSONResponse(dash.layout())

    async def events(request):
        return EventSourceResponse(dash.events(request), ping=15)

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
        raw = await request.body()
        if len(raw) > MAX_BODY:
            raise ConsoleInputError(f"request too large ({len(raw)} bytes)")
        try:
            data = json.loads(raw or b"{}")
        except json.JSONDecodeError:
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
    return Starlette(routes=routes, middleware=[Middleware(TokenCheck, token=dash.token)])
