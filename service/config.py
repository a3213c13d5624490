"""Settings from the environment (prefix AUVPLAN_), behind a cached get_settings()."""

from __future__ import annotations

import os
from functools import lru_cache

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Service settings; each can be set as AUVPLAN_<NAME> in the environment."""

    model_config = SettingsConfigDict(env_prefix="AUVPLAN_", extra="ignore")

    host: str = Field(default="127.0.0.1", description="address the server binds")
    port: int = Field(default=8000, description="port the server binds")
    workers: int = Field(
        default_factory=lambda: max(1, min(os.cpu_count() or 1, 4)),
        ge=1,
        le=64,
        description="solver worker processes (one BLAS/OpenMP thread each)",
    )
    queue_size: int = Field(
        default=8, ge=0, le=1024, description="requests that may wait for a worker before 503"
    )
    max_body_bytes: int = Field(default=1_048_576, ge=1024, description="larger bodies get 413")
    max_dataset_bytes: int = Field(
        default=64 * 1_048_576,
        ge=1024,
        description="larger forecast files (POST /currents) get 413",
    )
    retry_after: int = Field(default=2, ge=1, description="Retry-After seconds of a 503")
    warm_up: bool = Field(default=True, description="solve a small problem in each worker at start")
    prebuild_obstacles: list[int] = Field(
        default=[1, 0, 2],
        description="at warm-up, the numbers of obstacles whose shooting functions are loaded "
        "compiled from the cache or built (detached, niced, one build per structure across all "
        "processes sharing AUVPLAN_CACHE_DIR; AUVPLAN_MAX_COMPILES at once, default 1; "
        "AUVPLAN_COMPILE_NICE, default 10); JSON, e.g. [1]",
    )
    worker_max_rss_mb: float = Field(
        default=1024,
        ge=0,
        allow_inf_nan=False,
        description="resident memory (MB) past which a solver worker is replaced after its task "
        "(its result is delivered, nothing in flight fails; the replacement warms up when "
        "WARM_UP is on); 0: no limit",
    )
    data_dir: str = Field(
        default="./var", description="where the job store lives (relative to the working dir)"
    )
    job_time_limit: float = Field(
        default=600, gt=0, description="hard wall-time limit of one job (s); then it fails"
    )
    max_queued_jobs: int = Field(
        default=100, ge=1, description="queued jobs beyond which POST /jobs gets 503"
    )
    job_shutdown_grace: float = Field(
        default=20, ge=0, description="seconds running jobs may finish at shutdown (then requeued)"
    )
    database_url: str | None = Field(
        default=None,
        description="postgresql://user:password@host:port/dbname: the job store on PostgreSQL, "
        "shared by every replica of the service; unset: the SQLite file in DATA_DIR (one "
        "replica). A URL that is malformed or does not connect stops start-up",
    )
    database_wait: float = Field(
        default=0,
        ge=0,
        le=3600,
        allow_inf_nan=False,
        description="seconds start-up waits for DATABASE_URL's server to answer (a database "
        "started beside the service); then a URL that does not connect stops start-up",
    )
    job_lease: float = Field(
        default=30,
        ge=1,
        le=3600,
        allow_inf_nan=False,
        description="seconds a replica holds a running job without renewing its lease (it "
        "renews every third of it); a job whose replica died runs elsewhere after this",
    )
    dask_scheduler: str | None = Field(
        default=None, description="address of a Dask scheduler: jobs run there, not locally"
    )
    # Per-request limits (checked by service.inputs.request_bounds before a request takes a
    # worker or a job slot). Where the request schema has its own bound, a setting may only
    # lower it.
    max_obstacles: int = Field(
        default=16,
        ge=0,
        le=16,
        description="most obstacles in one request (the schema's own bound is 16)",
    )
    max_vehicles: int = Field(
        default=8,
        ge=2,
        le=32,
        description="most vehicles in one fleet request (the schema's own bound is 32)",
    )
    fleet_processes: int = Field(
        default=0,
        ge=0,
        le=32,
        description="a fleet's distributed scheme runs each iteration's per-vehicle solves in "
        "a local pool of this many processes inside the worker; 0: one after the other",
    )
    max_nodes: int = Field(
        default=2000,
        ge=4,
        le=2000,
        description="most mesh intervals (options.nodes) of one solve (the schema's bound: 2000)",
    )
    max_samples: int = Field(
        default=20001,
        ge=2,
        le=20001,
        description="most output samples (options.samples) of one plan, and most times of one "
        "POST /obstacles (the schema's bound: 20001)",
    )
    min_horizon: float = Field(
        default=1e-3,
        gt=0,
        allow_inf_nan=False,
        description="shortest planning horizon T (s): below it the mesh times are not distinct",
    )
    max_horizon: float = Field(
        default=3600.0,
        gt=0,
        allow_inf_nan=False,
        description="longest planning horizon T (s)",
    )
    max_magnitude: float = Field(
        default=1e6,
        gt=0,
        allow_inf_nan=False,
        description="largest |number| in the start and goal states (m, rad, m/s, rad/s), the "
        "input limits (N, N m) and the vehicle parameters: far beyond any real mission, far "
        "below where the solve's (or the plot's) arithmetic overflows",
    )
    max_expression_length: int = Field(
        default=500,
        ge=1,
        le=500,
        description="longest motion-law text in characters (the parser's own bound is 500)",
    )

    max_track_samples: int = Field(
        default=10_000,
        ge=2,
        le=100_000,
        description="most samples of one obstacle track (the schema's own bound is 100000)",
    )

    max_zone_vertices: int = Field(
        default=2000,
        ge=4,
        le=5000,
        description="most vertices of one zone or the region, all rings (the schema's own "
        "bound is 5000 a ring)",
    )

    # Access (service.auth): API keys, the per-key request rate, anonymous service.
    api_keys_file: str | None = Field(
        default=None,
        description="file of API keys, one '<key-id> <sha256 of the key, hex>' a line: with "
        "it every endpoint but /health, /docs, /openapi.json and the page needs "
        "'Authorization: Bearer <key>'; without it the service is anonymous",
    )
    allow_anonymous: bool = Field(
        default=False,
        description="serve without API keys on a non-loopback address (refused otherwise)",
    )
    rate_limit: float = Field(
        default=10.0,
        ge=0,
        allow_inf_nan=False,
        description="requests per second one API key may make on average (429 beyond); 0: none",
    )
    rate_burst: int = Field(
        default=20, ge=1, description="requests one API key may make at once (the bucket's size)"
    )

    # Live replanning (WS /replan, service.api.replan).
    replan_idle_timeout: float = Field(
        default=60.0,
        gt=0,
        allow_inf_nan=False,
        description="seconds a /replan session may go without a message before it is closed",
    )
    replan_sessions_per_key: int = Field(
        default=4,
        ge=1,
        description="open /replan sessions one API key (or the anonymous service) may hold",
    )


@lru_cache
def get_settings() -> Settings:
    return Settings()
