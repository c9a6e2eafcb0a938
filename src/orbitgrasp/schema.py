"""The building blocks of the data schemas (scenario, campaign, thruster layouts, sensors): one
strict pydantic base and the common constrained types, so every schema refuses the same things.

``Strict`` forbids unknown keys (a typo is an error, not a silent default), is immutable, and
refuses NaN and infinities. Units are SI and stated by each field's name (``_m``, ``_kg``, ``_s``).
"""

from __future__ import annotations

from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Positive = Annotated[float, Field(gt=0)]
NonNegative = Annotated[float, Field(ge=0)]


class Strict(BaseModel):
    """Base of every schema model: unknown keys forbidden, frozen, finite numbers only."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)
