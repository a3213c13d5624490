"""One live replanning session of ``WS /replan``: its state in one object, :class:`Session`.

Three tasks share a session: the reader takes every message off the socket and stamps its
arrival (before any earlier message is parsed), the receiver parses and validates (an error
answer for a malformed one, the session stays open), and the stepper plans. An update that
arrives while a step runs waits in one slot: a newer update replaces it, and the answer to
the one planned says in ``skipped`` how many were passed over.

Each update is answered within its deadline, counted from its arrival: the step runs in a
worker with what is left of it (:func:`service.work.replanning.step_task`) while the API process
proves, beside it, whether the previous plan's remainder may be kept
(:func:`solvers.replan.kept_verdict`: an obstacle that did not change is proven by the
plan's stored certificate, in microseconds; only what changed is proven again). The answer is
``optimal`` (a new plan, verified), ``kept`` (no new plan in time, the remainder proven) or
``no_plan`` (neither, with the reason), sent at the deadline at the latest. A step still
running then is not lost: when it ends verified, its plan becomes the session's plan, which
the next update keeps or starts from. The steps keep a small extra margin
(``keep_margin``) so that a plan can be kept from a measured state that is a little off it.

The session's NLP is built when it starts: by the start plan's worker after the plan, by the
other workers right after it; a step never refuses to build. The last warm plan lives here,
not in a worker, so any worker can take the next step: a worker that dies is replaced by the
pool, the step is tried once more if time is left, and the session goes on.
"""

from __future__ import annotations

import asyncio
import contextlib
import socket
import time
import uuid
from dataclasses import replace
from typing import Any

import numpy as np
from pydantic import ValidationError
from starlette.websockets import WebSocket, WebSocketDisconnect, WebSocketState

from schemas.fleet import FleetRequest
from schemas.plan import PlanRequest
from schemas.replan import (
    DEFAULT_KEEP_MARGIN,
    AuthMessage,
    CloseMessage,
    ResumeMessage,
    StartMessage,
    UpdateMessage,
)
from service.config import Settings
from service.errors import ServiceBusy
from service.forecasts.use import check_dataset_owner
from service.inputs.colregs import kept_encounters
from service.inputs.plan_job import plan_job
from service.inputs.problems import build_problem
from service.inputs.request_bounds import check_request_bounds, check_state_bounds
from service.outputs.responses import backstop_seconds, no_plan_body, to_json
from service.work.fleet_session import FleetSteps
from service.work.replan_messages import (
    empty_plan,
    loc_text,
    localise_at,
    parse,
    validation_detail,
)
from service.work.replanning import (
    StepAnswer,
    StepTask,
    prepare_task,
    start_task,
    step_options,
    step_task,
)
from service.work.replanning import window_body as plan_part
from service.work.session_store import (
    LocalSessions,
    SessionRecords,
    resumed_message,
    save_record,
    start_of,
)
from service.work.step_deadline import (
    kept_by,
    retrieve,
    solve_within,
    start_kept_proof,
    worker_seconds,
)
from service.work.workers import Overdue, WorkerPool
from solvers.direct.planner import PlanOptions
from solvers.model.problem import Problem, ProblemError, check_problem
from solvers.replan import (
    Kept,
    ReplanError,
    WarmPlan,
    check_boundaries,
    kept_verdict,
    window_problem,
)

#: The replica a session runs on (the host's name: a container's id), in its first answer.
SERVER = socket.gethostname()

#: The methods a session starts with (its steps are collocation plans).
METHODS = ("collocation", "both")


class Session:
    """A replanning session (see the module). ``owner`` is the caller's key id."""

    def __init__(
        self,
        ws: WebSocket,
        pool: WorkerPool,
        settings: Settings,
        owner: str,
        records: SessionRecords | None = None,
    ) -> None:
        self.ws = ws
        self.records = records if records is not None else LocalSessions()
        self.session_id = uuid.uuid4().hex  # or the resumed session's
        self.server = SERVER
        self.fleet: FleetSteps | None = None  # a fleet's session: its half
        self._resume: dict[str, Any] | None = None  # the record being resumed
        self._step_nodes: int | None = None
        self.pool = pool
        self.settings = settings
        self.owner = owner
        self.request: PlanRequest | None = None  # with the last obstacles and goal
        self.mission: Problem | None = None  # its problem, on mission time
        self.deadline = 0.1
        self.steps: PlanOptions | None = None  # the planner's options of the steps
        self.warm: WarmPlan | None = None  # the last proven plan
        self.last_t = 0.0
        self.seq = 0
        self.started = False
        self.busy = False
        self._start: tuple[StartMessage, float] | None = None
        self._pending: tuple[UpdateMessage, float] | None = None
        self._skipped = 0
        self.keep_margin = DEFAULT_KEEP_MARGIN
        self._screened: dict[Any, Any] = {}  # an obstacle's identity: its screened copy
        self._order = 0  # steps submitted so far; the session's plan is from step _warm_order
        self._warm_order = 0
        self._wake = asyncio.Event()
        self._send_lock = asyncio.Lock()

    # -------------------------------------------------------------------- the connection
    async def send(self, message: dict[str, Any]) -> None:
        async with self._send_lock:
            if self.ws.application_state == WebSocketState.CONNECTED:
                await self.ws.send_text(to_json(message).decode())

    async def error(self, detail: str) -> None:
        await self.send({"type": "error", "detail": detail})

    async def close(self, reason: str) -> None:
        await self.send({"type": "closed", "reason": reason})
        with contextlib.suppress(RuntimeError):
            await self.ws.close(1000)

    async def receive(self) -> str | None:
        """The next text (or UTF-8 binary) message; None once the client is gone."""
        message = await self.ws.receive()
        if message["type"] == "websocket.disconnect":
            return None
        text = message.get("text")
        if text is None:
            data = message.get("bytes") or b""
            text = data.decode("utf-8", "replace")
        return str(text)

    async def _read(self, inbox: asyncio.Queue[tuple[str | None, float]]) -> None:
        """Take every message off the socket as it comes, stamped with its arrival
        (monotonic s), before the receiver parses any earlier one."""
        while True:
            try:
                text = await self.receive()
            except (WebSocketDisconnect, RuntimeError):
                text = None
            await inbox.put((text, time.monotonic()))
            if text is None:
                return

    async def run(self) -> None:
        """Serve the session until the client closes it, leaves, or is idle too long."""
        inbox: asyncio.Queue[tuple[str | None, float]] = asyncio.Queue()
        tasks = [asyncio.create_task(self._steps()), asyncio.create_task(self._read(inbox))]
        try:
            idle = self.settings.replan_idle_timeout
            while True:
                try:
                    text, arrived = await asyncio.wait_for(inbox.get(), idle)
                except TimeoutError:
                    if self.busy:
                        continue  # a long start plan is no idleness of the client
                    await self.close(f"idle: no message for {idle:g} s")
                    return
                if text is None or not await self.handle(text, arrived):
                    return
        finally:
            for task in tasks:
                task.cancel()
            for task in tasks:
                with contextlib.suppress(asyncio.CancelledError):
                    await task

    async def handle(self, text: str, arrived: float | None = None) -> bool:
        """Act on one client message (arrived at monotonic ``arrived`` s); False when the
        session ends."""
        arrived = time.monotonic() if arrived is None else arrived
        if len(text) > self.settings.max_body_bytes:
            await self.error(f"message larger than {self.settings.max_body_bytes} bytes")
            return True
        try:
            msg = parse(text)
        except ValidationError as exc:
            await self.error(validation_detail(exc))
            return True
        if isinstance(msg, CloseMessage):
            await self.close("closed by the client")
            return False
        if isinstance(msg, AuthMessage):
            await self.error("type: this session is authenticated already")
        elif isinstance(msg, ResumeMessage):
            await self._resume_from(msg.session)
        elif isinstance(msg, StartMessage):
            if self.started:
                await self.error("type: the session has started already (one start a session)")
            else:
                self.started = True
                self._start = (msg, time.time())
                self._wake.set()
        elif not self.started:
            await self.error("type: send a start message before updates")
        else:
            if self._pending is not None:
                self._skipped += 1
            self._pending = (msg, arrived)
            self._wake.set()
        return True

    async def _resume_from(self, session_id: str) -> None:
        """Open the session ``session_id`` again from its record (service.work.session_store)."""
        if self.started:
            await self.error("type: the session has started already (resume opens one)")
            return
        try:
            record = await asyncio.to_thread(self.records.load, session_id, self.owner)
        except Exception as exc:  # the store down
            await self.error(f"session: the session cannot be resumed now ({exc})")
            return
        if record is None:
            await self.error(f"session: no session {session_id!r} to resume")
            return
        self.started, self.session_id, self._resume = True, session_id, record
        self._start = (start_of(record), time.time())
        self._wake.set()

    def _remember(self, answer: dict[str, Any]) -> None:
        """Write the session's record with the answer just sent, in a thread beside it."""
        request = self.fleet.request if self.fleet is not None else self.request
        if request is None:
            return
        settings = {
            "deadline": self.deadline,
            "step_nodes": self._step_nodes,
            "keep_margin": self.keep_margin,
        }
        args = (self.records, self.session_id, self.owner, request, settings, answer)
        job = asyncio.get_running_loop().run_in_executor(None, save_record, *args)
        job.add_done_callback(retrieve)

    # -------------------------------------------------------------------- planning
    async def _steps(self) -> None:
        while True:
            await self._wake.wait()
            self._wake.clear()
            if self._start is not None:
                start, self._start = self._start, None
                self.busy = True
                try:
                    await self._do_start(*start)
                finally:
                    self.busy = False
            while self._pending is not None:
                update, received = self._pending
                skipped, self._pending, self._skipped = self._skipped, None, 0
                if self.request is None and self.fleet is None:
                    await self.error(f"t: the update at t = {update.t:g} s has no session plan")
                    continue
                self.busy = True
                try:
                    await self._do_update(update, received, skipped)
                finally:
                    self.busy = False

    async def _do_start(self, msg: StartMessage, received: float) -> None:
        """Plan the session's request (seq 0), as POST /plan does; the steps' NLP is built
        beside it in the other workers. A fleet's start is its half's (:class:`FleetSteps`)."""
        req = msg.request
        if isinstance(req, FleetRequest):
            self.fleet = FleetSteps(self)
            self._step_nodes, self.deadline, self.keep_margin = (
                msg.step_nodes, msg.deadline, msg.keep_margin
            )  # fmt: skip
            if not await self.fleet.start(msg, received):
                self.fleet = None
            return
        t0 = time.monotonic()
        try:
            if req.free_horizon:
                raise ProblemError(("horizon",), "replanning needs a fixed arrival time")
            if req.method not in METHODS:
                raise ProblemError(
                    ("method",), f"sessions plan by collocation: method one of {list(METHODS)}"
                )
            check_request_bounds(req, self.settings)
            check_dataset_owner(req, self.owner, self.settings.data_dir)
            job = plan_job(req)
        except ProblemError as exc:
            self.started = False
            await self.error(f"{loc_text(('request', *exc.loc))}: {exc.message}")
            return
        mission = job.problem
        limit = backstop_seconds(job.answering.max_wall_time)
        steps = step_options(job.method.plan, msg.step_nodes)
        self.keep_margin, self._step_nodes = msg.keep_margin, msg.step_nodes
        planned: tuple[Any, ...] | None = None
        try:
            body, warm, planned = await self.pool.run_within(
                limit, start_task, job, received, steps, self.keep_margin
            )
        except Overdue:
            body, warm = no_plan_body(req.method, job.answering.max_wall_time, limit), None
        except ServiceBusy:
            self.started = False
            await self.error("all solver workers are busy; send the start again later")
            return
        if planned is not None:  # the steps plan among the pieces that matter (screened)
            self._screened = {
                ob.identity(): sc for ob, sc in zip(mission.obstacles, planned, strict=True)
            }
            mission = replace(mission, obstacles=planned)
        for _ in range(self.pool.workers - 1):  # the other workers build the steps' NLP
            prepared = asyncio.ensure_future(
                self.pool.run_within(limit, prepare_task, mission, steps)
            )
            prepared.add_done_callback(retrieve)
        req = kept_encounters(req, job.rules)  # options.colregs: kept for the session
        self.request, self.mission, self.deadline, self.steps = req, mission, msg.deadline, steps
        self.warm, self.last_t, self.seq = self._floored(warm), 0.0, 0
        latency = time.monotonic() - t0
        if self._resume is not None:  # its last answer, and updates from its t0 on
            record, self._resume = self._resume, None
            self.seq, self.last_t = int(record["seq"]), float(record["t0"])
            await self.send(resumed_message(self.session_id, record, SERVER))
        else:
            head = {"type": "plan", "seq": 0, "t0": 0.0, "latency": latency, "skipped": 0}
            first = {**head, "late": False, "deadline": self.deadline, "server": SERVER}
            first = {**first, "session": self.session_id, **body}
            await self.send(first)
            self._remember(first)
        if self.warm is not None:  # once, so that the first update finds this process warm
            ids = [ob.identity() for ob in mission.obstacles]
            window = window_problem(mission, 0.0, mission.start)
            await asyncio.get_running_loop().run_in_executor(
                None, kept_verdict, self.warm, window, 0.0, 1.0, ids
            )

    def _floored(self, warm: WarmPlan | None) -> WarmPlan | None:
        """The plan with the steps' margins at least the session's keep margin."""
        if warm is None or not warm.margins.size:
            return warm
        return replace(warm, margins=np.maximum(warm.margins, self.keep_margin))

    def _measured(self, msg: UpdateMessage) -> tuple[float, ...]:
        """The update's state as a start is checked (the same limits and wording, at
        ``state``), on the session's chart when it has one; ProblemError naming the field."""
        assert self.request is not None
        if msg.state is None:  # a fleet's update (vehicles), to a single plan's session
            raise ProblemError(("vehicles",), "this session plans one vehicle: give its state")
        check_state_bounds(msg.state, self.settings, ("state",))
        if msg.goal is not None:
            check_state_bounds(msg.goal, self.settings, ("goal",))
        frame = self.request.frame
        parts: list[tuple[tuple[str | int, ...], Any]] = [(("state",), msg.state)]
        if msg.goal is not None:
            parts.append((("goal",), msg.goal))
        parts += [(("obstacles", i), ob) for i, ob in enumerate(msg.obstacles or [])]
        for loc, part in parts:
            localise_at(part, frame, loc)
        for i, ob in enumerate(msg.obstacles or []):
            ob.name = ob.name or f"ob{i + 1}"
        return msg.state.as_tuple()

    def _updated(self, msg: UpdateMessage) -> tuple[PlanRequest, Problem]:
        """The request and mission problem with the update's obstacles and goal (the last
        ones where it gives none); ProblemError naming the field."""
        assert self.request is not None and self.mission is not None
        changes: dict[str, Any] = {}
        if msg.obstacles is not None:
            changes["obstacles"] = msg.obstacles
        if msg.goal is not None:
            changes["goal"] = msg.goal
        if not changes:
            return self.request, self.mission
        req = self.request.model_copy(update=changes)
        check_request_bounds(req, self.settings)
        problem = build_problem(req, check=False)
        if msg.goal is not None:  # elsewhere: among every piece of every zone from now on
            self._screened.clear()
        kept = tuple(self._screened.get(ob.identity(), ob) for ob in problem.obstacles)
        return req, replace(problem, obstacles=kept)

    async def _do_update(self, msg: UpdateMessage, received: float, skipped: int) -> None:
        """Plan one update and answer it within the deadline (see the module)."""
        if self.fleet is not None:
            await self.fleet.update(msg, received, skipped)
            return
        deadline_at = received + self.deadline
        t = msg.t
        try:
            if t < self.last_t:
                raise ReplanError(("t",), f"expected t >= {self.last_t:g} s (the last update's)")
            state = self._measured(msg)
            req, mission = self._updated(msg)
            window = window_problem(mission, t, state)
            if mission is self.mission:  # its laws are proven: only the ends are new
                check_boundaries(window)
            else:
                check_problem(window)
        except (ProblemError, ReplanError) as exc:
            if tuple(exc.loc[:1]) != ("start",):
                await self.error(f"{loc_text(exc.loc)}: {exc.message} (the session is unchanged)")
                return
            # the measured state is inside a keep-out: what is known stands, nothing is planned
            self.request, self.mission, self.last_t = req, mission, t
            why = f"the measured state at t = {t:g} s: {exc.message.replace('at t = 0 s', 'now')}"
            await self._answer(t, received, skipped, "no_plan", why, None)
            return
        self.request, self.mission, self.last_t = req, mission, t
        ids = [ob.identity() for ob in mission.obstacles]
        # the step in a worker and, beside it, the proof of the previous plan's remainder
        step = asyncio.ensure_future(self._solve(window, t, deadline_at, ids))
        await asyncio.sleep(0)  # the step is handed to a worker before the proof takes the GIL
        job = start_kept_proof(deadline_at, kept_verdict, self.warm, window, t, ids)
        answer, reason = await step
        if answer is not None and answer.status == "optimal" and answer.warm is not None:
            job.add_done_callback(retrieve)
            self.warm = self._floored(answer.warm)
            await self._answer(t, received, skipped, "optimal", answer.message, answer.body)
            return
        if answer is not None:
            reason = f"the new plan is {answer.status}: {answer.message}"
            self._learn_margins(answer)
        kept = await kept_by(job, deadline_at)
        if kept is not None and kept.proven:
            await self._answer_kept(t, window, req, kept, reason, received, skipped)
            return
        not_kept = kept.reason if kept is not None else "its proof did not finish in time"
        message = f"no plan: {reason}; the previous plan is not kept: {not_kept}"
        await self._answer(t, received, skipped, "no_plan", message, None)

    async def _answer_kept(
        self,
        t: float,
        window: Problem,
        req: PlanRequest,
        kept: Kept,
        reason: str,
        received: float,
        skipped: int,
    ) -> None:
        """Answer ``kept``: the previous plan's remainder with its proof."""
        assert kept.states is not None and kept.controls is not None
        samples = req.options.samples
        body = plan_part(
            t, window, kept.states, kept.controls, kept.energy, kept.clearance, samples
        )
        body["solver"] = {"kept_offset": kept.offset, "kept_reused_proofs": kept.reused}
        message = (
            f"no new plan proven in time ({reason}); the previous plan's remainder is "
            f"proven clear of the updated keep-outs grown by {kept.offset:.3g} m (the "
            "measured position's distance from it)"
        )
        await self._answer(t, received, skipped, "kept", message, body)

    def _learn_margins(self, answer: StepAnswer) -> None:
        """Keep the larger clearance margins a failed step asks for (the next step's NLP
        starts from them; its plan is proven all the same)."""
        warm = self.warm
        if warm is None or answer.margins is None or len(answer.margins) != warm.margins.size:
            return
        grown = np.maximum(warm.margins, np.asarray(answer.margins, dtype=float))
        self.warm = replace(warm, margins=grown)

    def _adopt(self, later: asyncio.Future[Any], order: int) -> None:
        """A step (the ``order``-th submitted) that ended past its deadline: its plan, when
        verified and of a later step than the session's, becomes the session's (the next
        update keeps it or starts from it)."""
        if later.cancelled() or later.exception() is not None:
            return
        answer = later.result()
        if not isinstance(answer, StepAnswer) or answer.status != "optimal" or not answer.warm:
            return
        if order > self._warm_order:
            self.warm, self._warm_order = self._floored(answer.warm), order

    async def _solve(
        self, window: Problem, t: float, deadline_at: float, ids: list[Any]
    ) -> tuple[StepAnswer | None, str]:
        """The step in a worker with what is left of the deadline; tried once more when the
        worker was lost (the pool replaces it). (answer, "") or (None, why not)."""
        assert self.request is not None and self.steps is not None
        self._order += 1
        order = self._order
        request, steps, warm = self.request, self.steps, self.warm

        def task(left: float) -> StepTask:
            seconds = worker_seconds(left, request.options.max_wall_time)
            return StepTask(
                window, t, warm, steps, seconds, time.time(), request.options.samples, tuple(ids)
            )  # fmt: skip

        answer, reason = await solve_within(
            self.pool, deadline_at, step_task, task, lambda f: self._adopt(f, order)
        )
        if answer is not None and answer.status == "optimal" and answer.warm is not None:
            self._warm_order = max(self._warm_order, order)
        return answer, reason

    async def _answer(
        self,
        t: float,
        received: float,
        skipped: int,
        status: str,
        text: str,
        body: dict[str, Any] | None,
    ) -> None:
        """Send an update's answer: ``seq``, ``t0``, ``status``, ``latency`` (s from its
        arrival), ``skipped``, ``late`` (the latency beyond the deadline) and the plan."""
        self.seq += 1
        latency = time.monotonic() - received
        plan = body if body is not None else empty_plan()
        answer = {
            "type": "plan",
            "seq": self.seq,
            "t0": t,
            "status": status,
            "message": text,
            "latency": latency,
            "skipped": skipped,
            "late": latency > self.deadline,
            "deadline": self.deadline,
            "solver": {},
            "warnings": [],
            **plan,
        }
        await self.send(answer)
        self._remember(answer)


__all__ = ["Session", "loc_text", "parse", "validation_detail"]
