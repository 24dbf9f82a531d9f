"""The FastAPI application factory of the clinician dashboard.

create_app() wires one Store (SQLite), one Bus, the account service and the SessionManager
into the routes, installs the problem-shape error handlers and the body size limit, serves the
browser UI from static/ at / and the OpenAPI docs at /docs. Every /api route except login,
token and health needs a logged-in user.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles

from app.accounts import Accounts
from app.bus import Bus
from app.pretrain import PretrainJobs
from app.session.manager import SessionManager
from app.session.plants import PlantBounds, PlantFactory, bounds_for
from app.settings import Settings, get_settings
from app.storage.store import Store
from server import openapi, problems
from server.config import ServerSettings
from server.context import Context
from server.hardening.headers import SecurityHeaders, inline_script_hashes
from server.hardening.jsonguard import JsonGuard
from server.hardening.limits import BodyLimit
from server.routes import (
    auth,
    catalog,
    clinic,
    patients,
    policies,
    pretrain,
    sessions,
    stream,
    targets,
    users,
)
from server.schemas import HealthOut
from server.viewer.pose_feed import tapping_factory

PUBLIC_PATHS = frozenset({"/api/auth/login", "/api/auth/token", "/api/health"})
"""The only /api routes served to anonymous requests."""


def _low_priority() -> None:
    """Lowest CPU priority for a password-hashing thread (Linux nice is per thread; argon2's
    own lane threads inherit it), so that a login burst never starves session control, the
    emergency stop or the simulated walkers of CPU."""
    import os
    import threading

    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except (AttributeError, OSError):  # not Linux, or not permitted: bounded concurrency only
        pass


def create_app(
    settings: Settings | None = None,
    server_settings: ServerSettings | None = None,
    *,
    bus: Bus | None = None,
    plant_factory: PlantFactory | None = None,
    plant_bounds: PlantBounds | None = None,
) -> FastAPI:
    """Build the dashboard app. Storage and sessions are created now (so a TestClient works
    without entering the lifespan); the 3D view starts with the lifespan and everything is
    shut down at its end. plant_factory replaces app.session.plants.make_plant (tests,
    benchmarks); plant_bounds tells its plants' bounds before one is built (see
    SessionManager)."""
    settings = settings or get_settings()
    server_settings = server_settings or ServerSettings()
    store = Store(settings.database, writer=True)
    bus = bus or Bus()
    holder: list[Context] = []
    factory = tapping_factory(lambda: holder[0].viewer if holder else None, plant_factory)
    ctx = Context(
        settings=settings,
        server=server_settings,
        store=store,
        bus=bus,
        accounts=Accounts(
            store, ttl_s=server_settings.token_ttl_s, concurrency=server_settings.hash_concurrency
        ),
        manager=SessionManager(
            store,
            bus,
            settings,
            plant_factory=factory,
            plant_bounds=plant_bounds or (bounds_for if plant_factory is None else None),
        ),
        jobs=PretrainJobs(store),
        hash_pool=ThreadPoolExecutor(
            server_settings.hash_concurrency, thread_name_prefix="hash", initializer=_low_priority
        ),
    )

    holder.append(ctx)

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        if server_settings.viewer_enabled and ctx.viewer is None:
            from server.viewer.scene import Viewer3D

            ctx.viewer = Viewer3D(bus, port=server_settings.viewer_port)
        try:
            yield
        finally:
            ctx.manager.shutdown()
            ctx.estop_pool.shutdown(wait=False)
            if ctx.hash_pool is not None:
                ctx.hash_pool.shutdown(wait=False)
            if ctx.viewer is not None:
                ctx.viewer.stop()
                ctx.viewer = None

    app = FastAPI(
        title="kneetune",
        version="0.1.0",
        summary="Clinician dashboard: PICE impedance tuning of a powered knee prosthesis",
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
    )
    app.state.ctx = ctx
    problems.install(app)
    openapi.install(app, server_settings.cookie_name)
    app.add_middleware(JsonGuard)  # inside BodyLimit: only bodies within the size limit
    app.add_middleware(BodyLimit, max_bytes=server_settings.max_body_bytes)
    docs_hashes: dict[str, tuple[str, ...]] = {}
    app.add_middleware(
        SecurityHeaders,
        frame_origin=lambda: ctx.viewer.origin if ctx.viewer is not None else None,
        page_hashes=lambda path: docs_hashes.get(path, ()),
    )

    @app.get(
        "/api/health",
        tags=["meta"],
        response_model=HealthOut,
        responses={503: {"model": HealthOut, "description": "storage unusable"}},
    )
    def health() -> Response:
        """Liveness and storage probe (public): 200 with ok true when the database can be
        read and written, 503 with ok false and the storage state (read_only, full,
        unavailable, delayed: e-stop or release rows waiting over 1 s) otherwise."""
        storage = ctx.store.health()
        journal = ctx.manager.storage_status()
        storage["journal"] = journal
        if storage["state"] == "ok" and journal["stalled"]:  # e.g. locked by another process
            storage["state"] = "delayed"
        ok = storage["state"] == "ok"
        body = {"ok": ok, "storage": {k: v for k, v in storage.items() if k != "path"}}
        return JSONResponse(body, status_code=200 if ok else 503)

    for module in (
        auth,
        users,
        patients,
        catalog,
        policies,
        pretrain,
        sessions,
        clinic,
        targets,
        stream,
    ):
        app.include_router(module.router)

    static_dir = server_settings.static_dir

    swagger = get_swagger_ui_html(
        openapi_url="/openapi.json",
        title="kneetune API",
        swagger_js_url="/static/vendor/swagger-ui/swagger-ui-bundle.js",
        swagger_css_url="/static/vendor/swagger-ui/swagger-ui.css",
        swagger_favicon_url="data:,",
    )
    docs_hashes["/docs"] = inline_script_hashes(bytes(swagger.body).decode())

    @app.get("/docs", include_in_schema=False)
    def docs() -> Response:
        """Swagger UI served from static/vendor (nothing is fetched from the internet); its
        one inline bootstrap script is allowed by hash in the CSP."""
        return swagger

    @app.get("/", include_in_schema=False)
    def index() -> Response:
        return FileResponse(static_dir / "index.html", headers={"Cache-Control": "no-cache"})

    app.mount("/static", StaticFiles(directory=static_dir), name="static")
    return app
