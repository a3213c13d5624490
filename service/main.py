"""The ASGI app ``service.main:app``: routes, error handlers, the worker pool's lifetime."""

from __future__ import annotations

import asyncio
import sys
from collections.abc import AsyncIterator, Awaitable, Callable, MutableMapping
from contextlib import asynccontextmanager
from typing import Any

from fastapi import Depends, FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import HTMLResponse
from fastapi.staticfiles import StaticFiles
from swagger_ui_bundle import swagger_ui_path

from schemas.plan import AVAILABLE_METHODS
from service import auth, errors
from service.api import currents, export, ics, jobs, pages, plan, plot, replan, track
from service.api.openapi import for_clients
from service.config import Settings, get_settings
from service.work.ics_store import IcsStore
from service.work.jobs import JobService, StoreError, StoreUnavailable, open_store
from service.work.jobs.pg_rates import SharedBuckets
from service.work.jobs.pg_store import PgJobStore
from service.work.session_store import LocalSessions, PgSessions
from service.work.workers import WorkerPool
from solvers.indirect.codegen.cache import status as codegen_report

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

VERSION = "0.1.0"


class BodyLimit:
    """Refuse request bodies larger than ``limit`` bytes with 413 problem+json, whether the
    size is announced (Content-Length) or only found while reading (chunked).

    The body is read here, before the app sees it (at most ``limit`` bytes are held), and
    handed on in one piece: the app's own body parsing never meets the limit half-way (it
    would turn that into a 400)."""

    def __init__(self, app: ASGIApp, limit: int, files: int | None = None) -> None:
        self.app = app
        self.default = limit
        #: the limit of POST /currents (a forecast file), when larger
        self.files = files if files is not None else limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        limit = self.files if scope.get("path", "").rstrip("/") == "/currents" else self.default
        for name, value in scope.get("headers", []):
            if name == b"content-length" and value.isdigit() and int(value) > limit:
                await self._reject(scope, receive, send, limit)
                return
        chunks: list[bytes] = []
        seen = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away: nobody to answer
                return
            body = message.get("body", b"")
            seen += len(body)
            if seen > limit:
                await self._reject(scope, receive, send, limit)
                return
            chunks.append(body)
            if not message.get("more_body", False):
                break
        pending: list[Message] = [
            {"type": "http.request", "body": b"".join(chunks), "more_body": False}
        ]

        async def replay() -> Message:
            return pending.pop(0) if pending else await receive()

        await self.app(scope, replay, send)

    async def _reject(self, scope: Scope, receive: Receive, send: Send, limit: int) -> None:
        response = errors.problem_response(
            413, f"request body larger than {limit} bytes", type_="/problems/too-large"
        )
        await response(scope, receive, send)


class StartupErrors:
    """A start-up refused for a setting (a bad keys file, a database URL that does not
    connect) is logged as its one line, not as a traceback; other failures are untouched."""

    EXPECTED = (auth.AccessConfigError, StoreError)

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "lifespan":
            await self.app(scope, receive, send)
            return

        async def plain(message: Message) -> None:
            # Starlette sends startup.failed from within its `except`: the error is current
            error = sys.exc_info()[1]
            if message["type"] == "lifespan.startup.failed" and isinstance(error, self.EXPECTED):
                message = {**message, "message": f"start-up refused: {error}"}
            await send(message)

        await self.app(scope, receive, plain)


def create_app(settings: Settings | None = None) -> FastAPI:
    cfg = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.access = access = auth.Access.from_settings(cfg)  # refuses a bad keys file
        store = await asyncio.to_thread(open_store, cfg)  # refuses a bad database URL
        app.state.sessions = LocalSessions()  # the replanning sessions' last plans
        if isinstance(store, PgJobStore):  # every replica counts each key's rate, and
            access.buckets = SharedBuckets(store.pool, access.buckets)
            app.state.sessions = PgSessions(store.pool)  # resumes any replica's session
        pool = WorkerPool(
            cfg.workers,
            cfg.queue_size,
            cfg.retry_after,
            max_rss_mb=cfg.worker_max_rss_mb,
            warm_replacements=cfg.warm_up,
        )
        app.state.pool = pool
        if cfg.warm_up:
            await pool.warm_up()
        app.state.jobs = await JobService.start(cfg, pool, store)
        # marks interrupted trainings failed
        app.state.ics = await asyncio.to_thread(IcsStore, cfg.data_dir, cfg.database_url)
        app.state.ready = True
        try:
            yield
        finally:
            await app.state.jobs.stop()  # running jobs finish or are requeued
            pool.shutdown()

    app = FastAPI(
        title="auvplan",
        version=VERSION,
        summary="Energy-optimal, verified paths for an underwater vehicle among moving obstacles",
        lifespan=lifespan,
        docs_url=None,  # served below from vendored assets: the page works without a CDN
        redoc_url=None,
    )
    app.mount("/static/swagger", StaticFiles(directory=str(swagger_ui_path)), name="swagger")

    @app.get("/docs", include_in_schema=False)
    async def docs() -> HTMLResponse:
        return get_swagger_ui_html(
            openapi_url="/openapi.json",
            title="auvplan - API",
            swagger_js_url="/static/swagger/swagger-ui-bundle.js",
            swagger_css_url="/static/swagger/swagger-ui.css",
            swagger_favicon_url="/static/swagger/favicon-32x32.png",
        )

    app.state.ready = False
    app.state.settings = cfg  # read by routes (service.inputs.request_bounds.app_settings)
    errors.install(app)
    app.add_exception_handler(StoreUnavailable, errors.store_unavailable)
    auth.install(app)
    keyed = [Depends(auth.caller)]  # 401 without a valid API key, 429 over its rate
    app.include_router(plan.router, dependencies=keyed)
    app.include_router(track.router, dependencies=keyed)
    app.include_router(plot.router, dependencies=keyed)
    app.include_router(pages.router)  # the page and its assets are public
    app.mount("/static", pages.static_files(), name="static")
    app.include_router(jobs.router, dependencies=keyed)
    app.include_router(jobs.batch_router, dependencies=keyed)
    app.include_router(export.router, dependencies=keyed)
    app.include_router(ics.router, dependencies=keyed)
    app.include_router(currents.router, dependencies=keyed)
    app.include_router(replan.router)  # its own access check (a WebSocket)

    @app.get("/health", tags=["service"])
    async def health() -> dict[str, Any]:
        """200 with status ok once the service can plan; ``memory``: the workers' resident
        memory (MB) after their last task, the limit and how many were recycled past it;
        ``jobs_backend``: where jobs run (``local``: the worker pool, ``dask``: a cluster);
        ``jobs_store``: where jobs are kept (``sqlite``: this replica's file, ``postgresql``:
        the database every replica shares);
        ``codegen``: whether compiled functions are on, and each structure of the cache with
        its state (``compiled``, ``queued``, ``compiling``, ``failed``, ``requested``), so a
        slower first answer can be told from a compile still running."""
        pool: WorkerPool | None = getattr(app.state, "pool", None)
        jobs_service = getattr(app.state, "jobs", None)
        return {
            "status": "ok" if app.state.ready else "starting",
            "version": VERSION,
            "workers": pool.workers if pool else 0,
            "in_flight": pool.in_flight if pool else 0,
            "methods": list(AVAILABLE_METHODS),
            "memory": pool.memory() if pool else None,
            "jobs_backend": jobs_service.runner.backend.name if jobs_service else None,
            "jobs_store": "postgresql" if cfg.database_url else "sqlite",
            "codegen": codegen_report(),
        }

    def openapi() -> dict[str, Any]:
        """The schema, with the problem+json error bodies the handlers really send, as
        generated clients and the docs page need it (service.api.openapi)."""
        if app.openapi_schema is None:
            schema = for_clients(errors.document_problems(FastAPI.openapi(app)))
            if cfg.api_keys_file:
                schema = auth.document_access(schema)
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    app.add_middleware(BodyLimit, limit=cfg.max_body_bytes, files=cfg.max_dataset_bytes)
    app.add_middleware(StartupErrors)
    return app


app = create_app()
