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
    retry_after: int = Field(default=2, ge=1, description="Retry-After seconds of a 503")
    warm_up: bool = Field(default=True, description="solve a small problem in each worker at start")


@lru_cache
def get_settings() -> Settings:
    return Settings()
