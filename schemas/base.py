"""The one strict base of the request models: unknown fields and non-finite numbers refused."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict


class StrictModel(BaseModel):
    """A request model: an unknown field, NaN or infinity is a 422 naming the field."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
