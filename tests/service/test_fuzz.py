"""Schemathesis against the running service's own /openapi.json (the suite's server).

Every operation gets schema-valid (positive) and schema-invalid (negative) requests, drawn
deterministically, a bounded number per operation, and every response is checked:

* ``not_a_server_error``: no 5xx, except a 503 that carries Retry-After (the documented
  answer when the solver workers are busy; the suite's server has one worker and a queue of
  one, so a job left running by another test can make a /plan wait its turn or be refused);
* ``status_code_conformance``, ``content_type_conformance``, ``response_headers_conformance``,
  ``response_schema_conformance``: the response is one the schema documents, in the media
  type and shape it documents (errors as application/problem+json);
* ``negative_data_rejection``: schema-invalid input is refused with a 4xx (413 included: a
  body made invalid by its size, such as more vertices than a zone may have, can be larger
  than the service reads, and is refused before it is parsed);
* ``positive_data_acceptance``: schema-valid input is accepted, **or refused with 422 or 503**:
  the schema cannot say that a motion law must parse, that the start must be outside every
  keep-out circle or that a reference's times must increase, so schema-valid input the
  service cannot plan is a 422 by contract (API.md);
* ``ignored_auth``: the service runs with an API key file and every request carries a key;
  for each operation that declares the bearer scheme the check sends the request again
  without the key and with a wrong one, and both must be refused (401);
* ``unsupported_method``, ``missing_required_header``, ``allow_header_conformance``,
  ``use_after_free``, ``ensure_resource_availability``: as built in (most have nothing to act
  on in this API: there is no required header);
* plus a check of our own: no error body carries a traceback or a file path.

Not run: the stateful phase (it chains operations through links the schema does not
declare) and ``max_response_time`` (timing belongs to the overload and load tests).

Solves are kept cheap: a schema-valid plan request is cut down before it is sent (a coarse
collocation mesh, one start, a 2 s wall-time budget, no tracking), a batch to two requests,
and jobs the fuzzer creates are cancelled at once. POST /ics/... (model training, slow, and
built elsewhere) is left out.
"""

from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable

# a dev dependency: until it is pinned in constraints.txt, a venv without it skips this module
schemathesis = pytest.importorskip("schemathesis", reason="schemathesis is not installed")

from schemathesis import Case, GenerationMode  # noqa: E402
from schemathesis.config import SchemathesisConfig  # noqa: E402
from schemathesis.core.failures import Failure  # noqa: E402
from schemathesis.schemas import BaseSchema  # noqa: E402

from tests.conftest import ROOT  # noqa: E402
from tests.servers import Server  # noqa: E402

MAX_EXAMPLES = 25

CONFIG = f"""
[generation]
mode = "all"
max-examples = {MAX_EXAMPLES}
deterministic = true
database = "none"

[phases.examples]
enabled = true
[phases.coverage]
enabled = false
[phases.fuzzing]
enabled = true
[phases.stateful]
enabled = false

[checks.not_a_server_error]
expected-statuses = ["2xx", "3xx", "4xx", "503"]
[checks.positive_data_acceptance]
expected-statuses = ["2xx", "404", "409", "422", "503"]
[checks.negative_data_rejection]
expected-statuses = [
  "400", "401", "403", "404", "405", "406", "409", "413", "415", "422", "428", "429", "5xx"
]
"""

#: Operations whose schema-valid requests are plan requests (a solve in a worker).
_PLAN_BODIES = {
    ("POST", "/plan"),
    ("POST", "/plot"),
    ("POST", "/jobs"),
    ("POST", "/export/{format}"),
}
_LEAKS = re.compile(r"Traceback|File \"|\.py\b|site-packages|" + re.escape(str(ROOT)))


def _labels() -> list[str]:
    """The operations to fuzz ("METHOD /path"), from the app's own schema (at collection)."""
    from service.main import app

    labels = []
    for path, operations in app.openapi()["paths"].items():
        for method in operations:
            if not (method == "post" and path.startswith("/ics/")):
                labels.append(f"{method.upper()} {path}")
    return labels


#: The fuzzer's API key (its SHA-256 is in the server's keys file).
FUZZ_KEY = "fuzz-0c4e7a19d2b6-key"


@pytest.fixture(scope="module")
def keyed(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[str, dict[str, str]]]:
    """A server with API keys (no rate limit) and the headers of the fuzzer's key; or the one
    at AUVPLAN_BASE_URL, with AUVPLAN_API_KEY as the key if it has keys."""
    external = os.environ.get("AUVPLAN_BASE_URL")
    if external:
        key = os.environ.get("AUVPLAN_API_KEY")
        yield external.rstrip("/"), ({"Authorization": f"Bearer {key}"} if key else {})
        return
    root: Path = tmp_path_factory.mktemp("fuzz")
    keys = root / "keys.txt"
    keys.write_text(f"fuzz {hashlib.sha256(FUZZ_KEY.encode()).hexdigest()}\n")
    server = Server(
        root / "data",
        root / "uvicorn.log",
        AUVPLAN_QUEUE_SIZE="1",
        AUVPLAN_API_KEYS_FILE=str(keys),
        AUVPLAN_RATE_LIMIT="0",
    )
    server.env.pop("AUVPLAN_WARM_UP")  # the default: warm the worker up, as in production
    try:
        yield server.start().url, {"Authorization": f"Bearer {FUZZ_KEY}"}
    finally:
        server.stop()


@pytest.fixture(scope="module")
def base(keyed: tuple[str, dict[str, str]]) -> str:
    return keyed[0]


@pytest.fixture(scope="module")
def headers(keyed: tuple[str, dict[str, str]]) -> dict[str, str]:
    return keyed[1]


@pytest.fixture(scope="module")
def api_schema(base: str, headers: dict[str, str]) -> BaseSchema:
    """The schema as the running service serves it (with the key as its bearer scheme's
    credentials: schemathesis sends it, and leaves it out where a case is about that)."""
    key = headers.get("Authorization", "").removeprefix("Bearer ")
    auth = f'\n[auth.openapi.bearerAuth]\nbearer = "{key}"\n' if key else ""
    config = SchemathesisConfig.from_str(CONFIG + auth)
    return schemathesis.openapi.from_url(base + "/openapi.json", config=config, timeout=30)


def _cheap_plan(body: dict[str, Any]) -> None:
    """Cut a schema-valid plan request down to a solve of a second or two."""
    body["method"] = "collocation"
    options = body.get("options")
    options = dict(options) if isinstance(options, dict) else {}
    options.update(
        nodes=min(int(options.get("nodes", 12)), 12),
        samples=min(int(options.get("samples", 21)), 21),
        max_wall_time=min(float(options.get("max_wall_time", 2.0)), 2.0),
        max_starts=1,
        max_refinements=0,
    )
    body["options"] = options
    body.pop("tracking", None)
    # into the configured limits (AUVPLAN_MIN/MAX_HORIZON, _MAX_STATE_MAGNITUDE), which the
    # schema does not state: out of them is a 422, tested elsewhere
    if isinstance(body.get("horizon"), int | float):
        body["horizon"] = min(max(float(body["horizon"]), 0.5), 60.0)
    for key in ("start", "goal"):
        state = body.get(key)
        if isinstance(state, dict):
            for name, value in state.items():
                if isinstance(value, int | float) and not isinstance(value, bool):
                    state[name] = max(-100.0, min(100.0, float(value)))
    # random text is almost never a motion law: put laws in, so that the numbers drawn for the
    # rest (states, clearances, limits, vehicle) reach the planner rather than a 422
    obstacles = body.get("obstacles")
    if isinstance(obstacles, list):
        for i, ob in enumerate(obstacles):
            if isinstance(ob, dict):
                ob["x"] = f"{3 + i} + 0.5*sin(t)" if isinstance(ob.get("x"), str) else ob.get("x")
                ob["y"] = f"{i} - 0.2*t" if isinstance(ob.get("y"), str) else ob.get("y")


def _cheapen(case: Case) -> None:
    if case.meta is None or not case.meta.generation.mode.is_positive:
        return  # a negative case stays as drawn: it is there to be refused
    key = (case.method.upper(), case.path)
    body: Any = case.body
    if key in _PLAN_BODIES and isinstance(body, dict):
        _cheap_plan(body)
    elif key == ("POST", "/batch") and isinstance(body, dict):
        requests = body.get("requests")
        if isinstance(requests, list):
            body["requests"] = requests[:2]
            for request in requests[:2]:
                if isinstance(request, dict):
                    _cheap_plan(request)
    elif key == ("POST", "/track") and isinstance(body, dict):
        tracking = body.get("tracking")
        if isinstance(tracking, dict):
            dt = tracking.get("dt")
            if isinstance(dt, int | float) and not isinstance(dt, bool):
                tracking["dt"] = max(float(dt), 0.05)  # <= 1 as the schema wants


def no_internals_in_errors(ctx: Any, response: Any, case: Case) -> bool | None:
    """Error bodies are problem details without tracebacks or file paths."""
    if response.status_code >= 400:
        text = response.content.decode("utf-8", "replace")
        if _LEAKS.search(text):
            raise Failure(
                operation=case.operation.label,
                title="Internal details in an error body",
                message=text[:500],
            )
    return None


def _cancel_created(base_url: str, headers: dict[str, str], case: Case, response: Any) -> None:
    """Cancel the jobs a case created (so that the one worker stays free)."""
    if case.method.upper() != "POST" or response.status_code not in (200, 202):
        return
    try:
        body = response.json()
    except ValueError:
        return
    if case.path == "/jobs":
        ids = [body.get("id")]
    elif case.path == "/batch":
        ids = [job.get("id") for job in body.get("jobs", [])]
    else:
        return
    for job_id in ids:
        if isinstance(job_id, str):
            httpx.delete(f"{base_url}/jobs/{job_id}", headers=headers, timeout=30)


@pytest.mark.parametrize("mode", [GenerationMode.POSITIVE, GenerationMode.NEGATIVE])
@pytest.mark.parametrize("label", _labels())
def test_api_conforms(
    api_schema: BaseSchema, base: str, headers: dict[str, str], label: str, mode: GenerationMode
) -> None:
    operation = api_schema.find_operation_by_label(label)
    if operation is None:
        pytest.skip(f"{label} is not in the served schema")

    @given(case=operation.as_strategy(generation_mode=mode))
    @settings(
        max_examples=MAX_EXAMPLES,
        derandomize=True,
        deadline=None,
        database=None,
        suppress_health_check=list(HealthCheck),
    )
    def check(case: Case) -> None:
        _cheapen(case)
        response = case.call(timeout=60)
        try:
            case.validate_response(response, additional_checks=[no_internals_in_errors])
        finally:
            _cancel_created(base, headers, case, response)

    try:
        check()
    except Unsatisfiable:
        if mode is GenerationMode.POSITIVE:
            raise
        pytest.skip(f"{label} has no input the schema constrains (nothing to violate)")
