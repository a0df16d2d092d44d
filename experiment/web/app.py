"""The browser session's web app (Starlette, ASGI): the page, jsPsych, the set's movies and the session's API.

Routes (every other path is 404; no directory is ever listed):

- ``GET /``: the page (static HTML; the participant id comes from the link's query, ``?participant=P07`` or the
  protocol's ``[web] participant_param`` such as Prolific's ``PROLIFIC_PID``).
- ``GET /lib/NAME``: jsPsych 8 and its plugins, from the npm folder `scripts/setup.sh` installs (``.web/``;
  ``package.json`` beside this file pins them), by a fixed list of names; ``GET /static/NAME``: the page's own
  script and style. ``GET /movies/ID.mp4``: a movie of the session's sets, by stimulus id only (no path reaches the
  file system), re-checked against its manifest when the file changed since the server started.
- ``GET /api/protocol`` and ``POST /api/begin|next|movie|answer|done``: `study.Study` (JSON in and out; a refusal
  is ``{"error": ...}`` with 400, 404 or 409).
- ``GET /admin/status`` (the ``session status`` table) and ``GET /admin/db`` (a consistent copy of the database)
  with ``Authorization: Bearer TOKEN``, only where the app has an admin token.

Every answer is committed (WAL, ``synchronous=FULL``, one transaction) before its POST is answered, by one
database thread (one SQLite connection, requests in order). Bounded: request bodies (``max_body`` bytes, 413),
requests per client and minute (``rate``, 429), texts and lists in a body (`study`). Every response carries a
Content-Security-Policy that lets a page load from this server alone (``default-src 'self'``; movies as ``blob:``
after preloading), ``X-Content-Type-Options: nosniff``, ``Referrer-Policy: no-referrer`` and no caching of the API.
"""

from __future__ import annotations

import asyncio
import contextlib
import hmac
import json
import shutil
import sqlite3
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from starlette.applications import Starlette
from starlette.background import BackgroundTask
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response
from starlette.routing import Route

from morphlab import manifest
from morphlab.errors import InputError
from morphlab.experiment.web.study import Refused, Study
from morphlab.experiment.web.vendor import check_vendor, npm_folder

HERE = Path(__file__).resolve().parent
STATIC = {"session.js": "text/javascript", "session.css": "text/css"}
MAX_BODY = 64 * 1024
RATE = 600  # requests per client and minute
CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; "
    "media-src 'self' blob:; connect-src 'self'; font-src 'self' data:; object-src 'none'; base-uri 'none'; "
    "form-action 'self'; frame-ancestors 'none'"
)  # jsPsych's plugins set style attributes: 'unsafe-inline' for styles only, never for scripts


class _Guard:
    """ASGI middleware: request bodies bounded, requests per client and minute bounded, security headers."""

    def __init__(self, app, max_body: int, rate: int):
        self.app, self.max_body, self.rate = app, max_body, rate
        self.seen: dict[str, tuple[float, int]] = {}  # client -> (minute began, requests in it)

    def _allowed(self, client: str) -> bool:
        now = time.monotonic()
        if len(self.seen) > 10_000:  # forget clients of past minutes: memory stays bounded
            self.seen = {c: v for c, v in self.seen.items() if now - v[0] < 60}
        began, count = self.seen.get(client, (now, 0))
        if now - began >= 60:
            began, count = now, 0
        self.seen[client] = (began, count + 1)
        return count < self.rate

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def secured(message):
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                headers += [
                    (b"content-security-policy", CSP.encode()),
                    (b"x-content-type-options", b"nosniff"),
                    (b"referrer-policy", b"no-referrer"),
                    (b"x-frame-options", b"DENY"),
                ]
                if not scope["path"].startswith(("/lib/", "/static/", "/movies/")):
                    headers.append((b"cache-control", b"no-store"))
                message = {**message, "headers": headers}
            await send(message)

        client = (scope.get("client") or ("unknown", 0))[0]
        if not self._allowed(client):
            response = JSONResponse({"error": "too many requests; wait a minute"}, 429, {"retry-after": "60"})
            return await response(scope, receive, secured)
        length = dict(scope.get("headers", [])).get(b"content-length")
        if length is not None and (not length.isdigit() or int(length) > self.max_body):
            response = JSONResponse({"error": f"request body over {self.max_body} bytes"}, 413)
            return await response(scope, receive, secured)
        received = 0

        async def bounded():
            nonlocal received
            message = await receive()
            received += len(message.get("body", b""))
            if received > self.max_body:  # a body without Content-Length (chunked) that grows too long
                raise _TooLarge
            return message

        try:
            await self.app(scope, bounded, secured)
        except _TooLarge:
            await JSONResponse({"error": f"request body over {self.max_body} bytes"}, 413)(scope, receive, secured)


class _TooLarge(Exception):
    pass


def create_app(
    protocol: str | Path,
    stimuli,
    db: str | Path,
    *,
    npm: str | Path | None = None,
    admin_token: str | None = None,
    test: bool = False,
    max_body: int = MAX_BODY,
    rate: int = RATE,
) -> Starlette:
    """The browser session's ASGI app for one protocol, its stimulus sets and one session database.

    Parameters
    ----------
    protocol, stimuli, db
        As for ``session run``: the protocol TOML, the set folder(s), the SQLite file.
    npm : str or Path, optional
        The npm folder holding jsPsych (``node_modules``); default the checkout's ``.web``.
    admin_token : str, optional
        Enables ``/admin/*`` for requests with ``Authorization: Bearer admin_token``.
    test : bool
        Sessions begun here are tests of the setup (marked; analyze leaves them out).
    max_body, rate : int
        Largest request body in bytes; requests per client and minute.

    Raises
    ------
    InputError
        For a bad protocol or set, a database that cannot be used or holds another study, jsPsych not installed
        (saying how to install it), an admin token shorter than 16 characters.
    """
    npm = npm_folder(npm)
    vendor = check_vendor(npm)
    if admin_token is not None and len(admin_token) < 16:
        raise InputError("--admin-token-file", None, "expected an admin token of at least 16 characters")
    own = {name: (HERE / "static" / name).read_bytes() for name in STATIC}
    page = (HERE / "static" / "index.html").read_bytes()
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="morphlab-db")  # one connection, used by one thread
    try:
        study = pool.submit(Study, protocol, stimuli, db, test).result()
    except BaseException:
        pool.shutdown()
        raise
    stamps = {name: _stamp(m.entry.path) for name, m in study.movies.items()}
    db_path = study.db.path

    async def in_db(fn, *args):
        return await asyncio.get_running_loop().run_in_executor(pool, fn, *args)

    async def index(request: Request) -> Response:
        return Response(page, media_type="text/html; charset=utf-8")

    async def lib(request: Request) -> Response:
        name = request.path_params["name"]
        if name not in vendor:
            return PlainTextResponse("not found", 404)
        kind = "text/css" if name.endswith(".css") else "text/javascript"
        return Response(vendor[name], media_type=f"{kind}; charset=utf-8")

    async def static(request: Request) -> Response:
        name = request.path_params["name"]
        if name not in own:
            return PlainTextResponse("not found", 404)
        return Response(own[name], media_type=f"{STATIC[name]}; charset=utf-8")

    async def movie(request: Request) -> Response:
        found = study.movies.get(request.path_params["name"])
        if found is None:
            return PlainTextResponse("not found", 404)
        entry = found.entry
        if _stamp(entry.path) != stamps[found.name]:  # changed on disk since the start: the manifest decides
            try:
                await in_db(manifest.check_movie, study.stimuli.set_of(entry.id), entry)
            except InputError as exc:
                print(f"morphlab session serve: {exc}", flush=True)
                return PlainTextResponse("this movie is not available", 503)
            stamps[found.name] = _stamp(entry.path)
        return FileResponse(entry.path, media_type=found.type.split(";")[0])

    settings = study.config()

    async def config(request: Request) -> Response:
        return JSONResponse(settings)

    def api(method):
        async def endpoint(request: Request) -> Response:
            if request.headers.get("content-type", "").split(";")[0].strip() != "application/json":
                return JSONResponse({"error": "expected a JSON body (Content-Type: application/json)"}, 415)
            try:
                body = json.loads(await request.body())
            except (ValueError, UnicodeDecodeError):
                return JSONResponse({"error": "expected a JSON object"}, 400)
            if not isinstance(body, dict):
                return JSONResponse({"error": "expected a JSON object"}, 400)
            try:
                return JSONResponse(await in_db(method, body))
            except Refused as exc:
                return JSONResponse({"error": exc.message, **exc.extra}, exc.status)
            except InputError as exc:  # the database failed (disk full, read-only): nothing of it was stored
                print(f"morphlab session serve: {exc}", flush=True)
                return JSONResponse({"error": "the server could not store this; it is tried again"}, 503)

        return endpoint

    def admin(handler):
        async def endpoint(request: Request) -> Response:
            given = request.headers.get("authorization", "")
            if admin_token is None or not hmac.compare_digest(given.encode(), f"Bearer {admin_token}".encode()):
                return PlainTextResponse("not found", 404)
            return await handler(request)

        return endpoint

    async def admin_status(request: Request) -> Response:
        from morphlab.experiment.status import status

        return PlainTextResponse(await in_db(status, [db_path], request.query_params.get("csv") == "1"))

    async def admin_db(request: Request) -> Response:
        folder = tempfile.mkdtemp(prefix="morphlab-admin-")
        copy = Path(folder) / "sessions.db"

        def backup():
            with contextlib.closing(sqlite3.connect(copy)) as out:
                study.db.con.backup(out)

        await in_db(backup)
        cleanup = BackgroundTask(shutil.rmtree, folder, ignore_errors=True)  # once the copy was sent
        return FileResponse(copy, media_type="application/vnd.sqlite3", filename=db_path.name, background=cleanup)

    @contextlib.asynccontextmanager
    async def lifespan(app):
        yield
        await in_db(study.close)
        pool.shutdown()

    routes = [
        Route("/", index),
        Route("/favicon.ico", lambda request: Response(status_code=204)),
        Route("/lib/{name}", lib),
        Route("/static/{name}", static),
        Route("/movies/{name}", movie),
        Route("/api/protocol", config),
        *(Route(f"/api/{name}", api(getattr(study, fn)), methods=["POST"])
          for name, fn in (("begin", "begin"), ("next", "next_step"), ("movie", "movie"), ("answer", "answer"),
                           ("done", "done"))),
        Route("/admin/status", admin(admin_status)),
        Route("/admin/db", admin(admin_db)),
    ]  # fmt: skip
    app = Starlette(routes=routes, lifespan=lifespan)
    app.state.study = study
    app.add_middleware(_Guard, max_body=max_body, rate=rate)
    return app


def _stamp(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_size, st.st_mtime_ns
