"""The building blocks of every configuration model: the strict base class, finite numbers,
fixed-length vectors, and the error a model-level check raises to blame one field."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import BaseModel, ConfigDict, Field

# Every model is strict (Strict below): YAML's true/on/yes, 1 for true, or a quoted "1.0" is not a
# number or a flag (an integer still is a number); and every number is finite unless said so.
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]
# YAML gives lists: a fixed-length pair or triple is a tuple validated from a list
Vec2 = Annotated[tuple[FiniteFloat, FiniteFloat], Field(strict=False)]
Vec3 = Annotated[tuple[FiniteFloat, FiniteFloat, FiniteFloat], Field(strict=False)]


def number(**bounds) -> Any:
    """A finite float field with bounds (gt, ge, lt, le)."""
    return Annotated[float, Field(allow_inf_nan=False, **bounds)]


class FieldProblem(ValueError):
    """Raised by a model-level check to blame one field (a dotted path below the model)."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(message)


class Strict(BaseModel):
    """Base of every configuration model: unknown keys are errors, values are immutable, types
    are strict (no bool for a number, no string for a number or a flag)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)




@dataclass(frozen=True)
class F:
    """A wire payload field's unit ("" for a count, a flag or a text) and its one-line meaning
    (the telemetry's and the jobs' TypedDicts annotate each field with one)."""

    unit: str
    meaning: str
