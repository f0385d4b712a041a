"""Numbers and booleans as JSON reads them: for every typed spec field, and for output.

What the OpenAPI schema promises is what is accepted: 5.0 is an integer, "5" and true are not
numbers, and only true/false are booleans.
"""

from __future__ import annotations

import math
from typing import Annotated, Any

from pydantic import BeforeValidator, Strict


def json_number(value: Any) -> Any:
    """Refuse what JSON Schema does not call a number: strings and booleans."""
    if isinstance(value, str | bool):
        raise ValueError("Input should be a number, not a string or a boolean")
    return value


def finite_or_none(value: float) -> float | None:
    """The value as JSON can hold it: an infinity (a bound that cannot stop, say) as null."""
    return value if math.isfinite(value) else None


Int = Annotated[int, BeforeValidator(json_number)]
Float = Annotated[float, BeforeValidator(json_number)]
Bool = Annotated[bool, Strict()]
