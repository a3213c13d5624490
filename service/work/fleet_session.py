"""A fleet's replanning session on ``WS /replan``: :class:`FleetSteps`, the fleet half of a
session (the connection, the message loop and the answers' framing are the session's,
:class:`service.work.replan_session.Session`, which hands a fleet's start and updates here).

The start plans the fleet as POST /plan does (seq 0, the fleet's answer). Each update gives
the mission time ``t`` and, in ``vehicles``, the measured state (and goal) of any vehicles;
a vehicle not given is where its plan has it at ``t``. The step runs in a worker with what is
left of the deadline (:func:`service.work.fleet_replanning.fleet_step_task`: every vehicle
replanned by priorities, every pair proven) while the API process proves, beside it, whether
the previous plans' remainders may be kept (:func:`solvers.fleet.replan.fleet_kept`). The
answer is ``optimal`` (every vehicle's new plan verified and every pair proven apart),
``kept`` (the remainders proven, each pair by its separation plus both vehicles' offsets) or
``no_plan`` (neither, with the reason). Each answer has every vehicle's plan part, every
pair's proof, the closest pair and the total energy.
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Hashable
from typing import Any, Protocol

from schemas.fleet import FleetRequest
from schemas.replan import StartMessage, UpdateMessage
from service.config import Settings
from service.errors import ServiceBusy
from service.inputs.fleet import FleetJob, fleet_job
from service.inputs.request_bounds import check_state_bounds
from service.outputs.responses import backstop_seconds
from service.work.fleet_replanning import (
    FleetStepAnswer,
    FleetStepTask,
    fleet_kept_body,
    fleet_prepare_task,
    fleet_start_task,
    fleet_step_task,
)
from service.work.replan_messages import loc_text, localise_at
from service.work.replanning import step_options
from service.work.session_store import resumed_message
from service.work.step_deadline import (
    kept_by,
    retrieve,
    solve_within,
    start_kept_proof,
    worker_seconds,
)
from service.work.workers import Overdue, WorkerPool
from solvers.direct.planner import PlanOptions
from solvers.fleet import Fleet
from solvers.fleet.replan import FleetWarm, fleet_kept, fleet_windows, measured_apart
from solvers.model.problem import ProblemError, check_problem
from solvers.replan import ReplanError, check_boundaries


class SessionPort(Protocol):
    """What the fleet half uses of its session."""

    pool: WorkerPool
    settings: Settings
    owner: str
    session_id: str
    started: bool
    seq: int
    server: str
    _resume: dict[str, Any] | None

    async def send(self, message: dict[str, Any]) -> None: ...

    async def error(self, detail: str) -> None: ...

    async def _answer(
        self, t: float, received: float, skipped: int, status: str, text: str,
        body: dict[str, Any] | None,
    ) -> None: ...  # fmt: skip

    def _remember(self, answer: dict[str, Any]) -> None: ...


def empty_fleet(names: tuple[str, ...]) -> dict[str, Any]:
    """The fleet part of an answer without plans."""
    return {
        "vehicles": [{"name": n, "plan": None} for n in names],
        "pairs": [],
        "closest": None,
        "total_energy": None,
    }


class FleetSteps:
    """The fleet half of a replanning session (see the module)."""

    def __init__(self, session: SessionPort) -> None:
        self.s = session
        self.request: FleetRequest | None = None  # with the last obstacles and goals
        self.job: FleetJob | None = None  # its translation, on mission time
        self.warm: FleetWarm | None = None  # the last proven plans
        self.order: tuple[int, ...] = ()
        self.steps: PlanOptions | None = None
        self.deadline = 0.1
        self.keep_margin = 0.0
        self.last_t = 0.0
        self._order = 0  # steps submitted; the session's plans are from step _warm_order
        self._warm_order = 0

    @property
    def names(self) -> tuple[str, ...]:
        assert self.job is not None
        return self.job.fleet.names

    # ------------------------------------------------------------------------- the start
    async def start(self, msg: StartMessage, received: float) -> bool:
        """Plan the fleet (seq 0); False when it could not start (the error is sent)."""
        s, req = self.s, msg.request
        assert isinstance(req, FleetRequest)
        t0 = time.monotonic()
        try:
            job = fleet_job(req, s.settings, s.owner)
        except ProblemError as exc:
            s.started = False
            await s.error(f"{loc_text(('request', *exc.loc))}: {exc.message}")
            return False
        steps = step_options(job.jobs[0].method.plan, msg.step_nodes)
        limit = backstop_seconds(job.max_wall_time)
        names = job.fleet.names
        try:
            body, warm, problems = await s.pool.run_within(
                limit, fleet_start_task, job, received, steps, msg.keep_margin
            )
        except Overdue:
            message = f"no fleet plan could be produced in time: none came within {limit:.3g} s"
            body, warm, problems = {"status": "time_limit", "message": message,
                                    **empty_fleet(names)}, None, None  # fmt: skip
        except ServiceBusy:
            s.started = False
            await s.error("all solver workers are busy; send the start again later")
            return False
        if problems is not None:
            for _ in range(s.pool.workers - 1):  # the other workers build the steps' NLPs
                prepared = asyncio.ensure_future(
                    s.pool.run_within(limit, fleet_prepare_task, problems, steps)
                )
                prepared.add_done_callback(retrieve)
        self.request, self.job, self.steps = req, job, steps
        self.deadline, self.keep_margin = msg.deadline, msg.keep_margin
        self.warm = warm
        planned = body.get("order") or list(names)
        self.order = warm.order if warm is not None else tuple(names.index(n) for n in planned)
        await self._first(body, time.monotonic() - t0)
        return True

    async def _first(self, body: dict[str, Any], latency: float) -> None:
        s = self.s
        if s._resume is not None:  # its last answer, and updates from its t0 on
            record, s._resume = s._resume, None
            s.seq, self.last_t = int(record["seq"]), float(record["t0"])
            await s.send(resumed_message(s.session_id, record, s.server))
            return
        head = {"type": "plan", "seq": 0, "t0": 0.0, "latency": latency, "skipped": 0}
        first = {**head, "late": False, "deadline": self.deadline, "server": s.server}
        first = {**first, "session": s.session_id, **body}
        await s.send(first)
        s._remember(first)

    # ------------------------------------------------------------------------- an update
    def _measured(self, msg: UpdateMessage) -> tuple[list[tuple[float, ...]], FleetRequest]:
        """Every vehicle's state at ``msg.t`` (measured, else its plan's) and the request with
        the update's obstacles and goals; ProblemError naming the field."""
        assert self.request is not None and self.job is not None
        req, names = self.request, self.names
        if msg.state is not None or msg.vehicles is None:
            raise ProblemError(
                ("state",), "this session plans a fleet: give each vehicle's state in vehicles"
            )
        given: dict[int, tuple[float, ...]] = {}
        vehicles = list(req.vehicles)
        for i, v in enumerate(msg.vehicles):
            if v.name not in names:
                raise ProblemError(("vehicles", i, "name"), f"no vehicle is named {v.name!r}")
            k = names.index(v.name)
            for field, part in (("state", v.state), ("goal", v.goal)):
                if part is None:
                    continue
                loc: tuple[str | int, ...] = ("vehicles", i, field)
                check_state_bounds(part, self.s.settings, loc)
                localise_at(part, req.frame, loc)
            given[k] = v.state.as_tuple()
            if v.goal is not None:
                vehicles[k] = vehicles[k].model_copy(update={"goal": v.goal})
        states = []
        for k, name in enumerate(names):
            if k in given:
                states.append(given[k])
            elif self.warm is not None:
                states.append(self.warm.position(k, msg.t))
            else:
                raise ProblemError(
                    ("vehicles",),
                    f"vehicle {name!r}: its measured state is needed (the session has no "
                    "plan to place it on)",
                )
        changes: dict[str, Any] = {"vehicles": vehicles}
        if msg.obstacles is not None:
            for i, ob in enumerate(msg.obstacles):
                localise_at(ob, req.frame, ("obstacles", i))
                ob.name = ob.name or f"ob{i + 1}"
            changes["obstacles"] = msg.obstacles
        return states, req.model_copy(update=changes)

    def _windows(self, msg: UpdateMessage) -> tuple[FleetRequest, FleetJob, Fleet]:
        """The updated request, its job and the fleet of windows at ``msg.t``; ProblemError
        or ReplanError naming the field."""
        assert self.job is not None
        if msg.t < self.last_t:
            raise ReplanError(("t",), f"expected t >= {self.last_t:g} s (the last update's)")
        states, req = self._measured(msg)
        assert self.request is not None
        changed = req.obstacles != self.request.obstacles or any(
            a.goal != b.goal for a, b in zip(req.vehicles, self.request.vehicles, strict=True)
        )
        job = fleet_job(req, self.s.settings, self.s.owner, check=False) if changed else self.job
        fleet, arrived = fleet_windows(job.fleet, msg.t, states)
        for k, window in enumerate(fleet.problems):
            try:
                if changed or arrived[k]:  # an arrived vehicle's window runs past its T
                    check_problem(window)
                else:
                    check_boundaries(window)
            except ProblemError as exc:
                raise ProblemError(
                    ("vehicles", k, *exc.loc), f"vehicle {self.names[k]!r}: {exc.message}"
                ) from exc
        return req, job, fleet

    async def update(self, msg: UpdateMessage, received: float, skipped: int) -> None:
        """Plan one fleet update and answer it within the deadline (see the module)."""
        s, t = self.s, msg.t
        deadline_at = received + self.deadline
        try:
            req, job, fleet = self._windows(msg)
        except (ProblemError, ReplanError) as exc:
            measured = exc.loc[:1] == ("vehicles",) and "start" in exc.loc
            if not measured:
                await s.error(f"{loc_text(exc.loc)}: {exc.message} (the session is unchanged)")
                return
            # a measured state inside a keep-out: what is known stands, nothing is planned
            _, req = self._measured(msg)
            self.request, self.last_t = req, t
            self.job = fleet_job(req, s.settings, s.owner, check=False)
            why = f"the measured state at t = {t:g} s: {exc.message.replace('at t = 0 s', 'now')}"
            await s._answer(t, received, skipped, "no_plan", why, empty_fleet(self.names))
            return
        self.request, self.job, self.last_t = req, job, t
        apart = measured_apart(fleet)
        if apart is not None:
            why = f"the measured states at t = {t:g} s: {apart}"
            await s._answer(t, received, skipped, "no_plan", why, empty_fleet(self.names))
            return
        ids = tuple(tuple(ob.identity() for ob in p.obstacles) for p in job.fleet.problems)
        step = asyncio.ensure_future(self._solve(fleet, t, deadline_at, ids))
        await asyncio.sleep(0)  # the step is handed to a worker before the proof takes the GIL
        proof = start_kept_proof(deadline_at, fleet_kept, self.warm, fleet, t, ids)
        answer, reason = await step
        if answer is not None and answer.status == "optimal" and answer.warm is not None:
            proof.add_done_callback(retrieve)
            self.warm = answer.warm
            assert answer.body is not None
            await s._answer(t, received, skipped, "optimal", answer.message, answer.body)
            return
        if answer is not None:
            reason = f"the new fleet plan is {answer.status}: {answer.message}"
        kept = await kept_by(proof, deadline_at)
        if kept is not None and kept.proven:
            body = fleet_kept_body(fleet, kept, t, req.options.samples)
            offsets = ", ".join(f"{v.offset:.3g}" for v in kept.vehicles)
            message = (
                f"no new fleet plan proven in time ({reason}); the previous plans' remainders "
                f"are proven clear of the updated keep-outs grown by each vehicle's offset "
                f"({offsets} m) and every pair apart by its separation plus both offsets"
            )
            await s._answer(t, received, skipped, "kept", message, body)
            return
        not_kept = kept.reason if kept is not None else "its proof did not finish in time"
        message = f"no plan: {reason}; the previous plans are not kept: {not_kept}"
        await s._answer(t, received, skipped, "no_plan", message, empty_fleet(self.names))

    async def _solve(
        self, fleet: Fleet, t: float, deadline_at: float, ids: tuple[tuple[Hashable, ...], ...]
    ) -> tuple[FleetStepAnswer | None, str]:
        """The step in a worker with what is left of the deadline, tried once more when the
        worker was lost. (answer, "") or (None, why not)."""
        assert self.request is not None and self.steps is not None
        self._order += 1
        order = self._order
        request, steps, warm = self.request, self.steps, self.warm

        def task(left: float) -> FleetStepTask:
            seconds = worker_seconds(left, request.options.max_wall_time)
            return FleetStepTask(
                fleet, t, warm, self.order, steps, seconds, time.time(),
                request.options.samples, ids, self.keep_margin,
            )  # fmt: skip

        answer, reason = await solve_within(
            self.s.pool, deadline_at, fleet_step_task, task, lambda f: self._adopt(f, order)
        )
        if answer is not None and answer.status == "optimal" and answer.warm is not None:
            self._warm_order = max(self._warm_order, order)
        return answer, reason

    def _adopt(self, later: asyncio.Future[Any], order: int) -> None:
        """A step that ended past its deadline: its plans, when proven and of a later step
        than the session's, become the session's."""
        if later.cancelled() or later.exception() is not None:
            return
        answer = later.result()
        if not isinstance(answer, FleetStepAnswer) or answer.warm is None:
            return
        if answer.status == "optimal" and order > self._warm_order:
            self.warm, self._warm_order = answer.warm, order


__all__ = ["FleetSteps", "SessionPort", "empty_fleet"]
