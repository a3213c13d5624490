"""Learned costate models (ICS): POST /ics/models, GET /ics/models, GET and DELETE
/ics/models/{id}. Training runs in the worker pool as a background task; the model's status
(training, ready, failed) is kept on disk, or in the shared store (see
:mod:`service.work.ics_store`)."""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterable, Iterator
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse, Response

from schemas.ics import IcsModelCreated, IcsModelList, IcsModelOut, IcsModelRequest
from service.api.dependencies import Pool
from service.auth import Caller
from service.errors import ServiceBusy, problem_response
from service.work.ics import scenario_problem, train_job
from service.work.ics_store import IcsStore
from service.work.pg_models import TRAINING_LEASE
from service.work.workers import WorkerPool
from solvers.ics.data import Executor

router = APIRouter(prefix="/ics/models", tags=["ics"])
log = logging.getLogger(__name__)

#: How long a training waits for a free worker before it fails (s).
MAX_WAIT_FOR_WORKER = 600.0

_tasks: set[asyncio.Task[None]] = set()


def get_ics(request: Request) -> IcsStore:
    """The app's model store (made on first use, which marks interrupted trainings failed)."""
    store: IcsStore | None = getattr(request.app.state, "ics", None)
    if store is None:
        from service.config import get_settings

        settings = get_settings()
        store = IcsStore(settings.data_dir, settings.database_url)
        request.app.state.ics = store
    return store


Store = Annotated[IcsStore, Depends(get_ics)]


def _not_found(model_id: str) -> JSONResponse:
    return problem_response(
        404, f"no ICS model with id {model_id!r}", type_="/problems/no-such-model"
    )


async def _on_pool(pool: WorkerPool, fn: Callable[..., Any], *args: Any) -> Any:
    """pool.run, waiting (up to MAX_WAIT_FOR_WORKER) while the pool is full."""
    waited = 0.0
    while True:
        try:
            return await pool.run(fn, *args)
        except ServiceBusy as exc:
            if waited >= MAX_WAIT_FOR_WORKER:
                raise RuntimeError("no worker became free to train the model") from exc
            await asyncio.sleep(exc.retry_after)
            waited += exc.retry_after


def _pool_map(pool: WorkerPool, loop: asyncio.AbstractEventLoop) -> Executor:
    """A map that runs each call in the worker pool, all of a batch at once (from a thread)."""

    def mapper(fn: Callable[[Any], Any], items: Iterable[Any]) -> Iterator[Any]:
        futures = [
            asyncio.run_coroutine_threadsafe(_on_pool(pool, fn, item), loop) for item in items
        ]
        return iter([f.result() for f in futures])

    return mapper


async def _train(store: IcsStore, pool: WorkerPool, model_id: str, payload: dict[str, Any]) -> None:
    """Train in a thread of the service: the training data's BVP solves fan out over the
    worker pool (one batch per round of warm starts, as wide as the pool), then the (small)
    fit runs in that thread."""
    error: str | None = None
    loop = asyncio.get_running_loop()
    keeper = asyncio.create_task(_keep_training(store, model_id))
    try:
        await asyncio.to_thread(
            train_job, payload, store.data_dir, model_id, _pool_map(pool, loop), pool.workers
        )
    except Exception as exc:  # the reason is kept with the model
        log.exception("ICS training %s failed", model_id)
        error = f"{type(exc).__name__}: {exc}"
    finally:
        keeper.cancel()
    await asyncio.to_thread(store.finish, model_id, error)


async def _keep_training(store: IcsStore, model_id: str) -> None:
    """Renew the training's lease in the shared store while it runs."""
    while True:
        await asyncio.sleep(TRAINING_LEASE / 3)
        try:
            await asyncio.to_thread(store.renew, model_id)
        except Exception as exc:  # the store down: the next renewal may get through
            log.warning("ICS training %s: lease not renewed: %s", model_id, exc)


@router.post(
    "",
    status_code=202,
    response_model=IcsModelCreated,
    responses={422: {"description": "a scenario or region that cannot be planned"}},
)
async def create_model(req: IcsModelRequest, store: Store, pool: Pool, owner: Caller) -> Any:
    """Train a model for the scenario and goal region; 202 with its id (poll GET
    /ics/models/{id} until ``ready`` or ``failed``)."""
    scenario_problem(req)  # 422 now, not a failed model later
    payload = req.model_dump(mode="json")
    status = await asyncio.to_thread(store.create, payload, owner)
    task = asyncio.create_task(_train(store, pool, status["id"], payload))
    _tasks.add(task)
    task.add_done_callback(_tasks.discard)
    return JSONResponse(
        {"id": status["id"], "status": "training"},
        status_code=202,
        headers={"Location": f"/ics/models/{status['id']}"},
    )


@router.get("", response_model=IcsModelList)
async def list_models(store: Store, owner: Caller) -> Any:
    """The caller's models, newest first (with their reports once ready)."""
    items = await asyncio.to_thread(store.all, owner)
    return {"items": [store.describe(s) for s in items]}


@router.get("/{model_id}", response_model=IcsModelOut, responses={404: {"description": "none"}})
async def get_model(model_id: str, store: Store, owner: Caller) -> Any:
    """A model's status and, once ready, its training report (another API key's: 404)."""
    status = await asyncio.to_thread(store.status, model_id, owner)
    if status is None:
        return _not_found(model_id)
    return store.describe(status)


@router.delete(
    "/{model_id}",
    status_code=204,
    response_class=Response,
    response_model=None,
    responses={404: {"description": "none"}},
)
async def delete_model(model_id: str, store: Store, owner: Caller) -> Response:
    """Delete a model (a training one is dropped when its training ends)."""
    if not await asyncio.to_thread(store.delete, model_id, owner):
        return _not_found(model_id)
    return Response(status_code=204)
