"""Learned state as plain arrays: the parameter header shared by the learned components.

Each component's ``to_arrays`` stores its constructor parameters as one 0-d JSON string
(``"params"``, with a format number) beside its numeric arrays; ``from_arrays`` reads them back
through :func:`read_params`, which checks presence, JSON and format in one place.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np

from kinesics.errors import KinesicsError


def params_array(fmt: int, params: dict[str, Any]) -> np.ndarray:
    """The ``"params"`` entry: format number and parameters as a 0-d JSON string array."""
    return np.array(json.dumps({"format": fmt, **params}))


def read_params(arrays: dict[str, np.ndarray], need: list[str], fmt: int,
                what: str) -> dict[str, Any]:
    """Check that ``need`` (and ``"params"``) are present and return the parameters.

    Raises
    ------
    KinesicsError
        Missing arrays, undecodable parameters, or another format number; the message names
        ``what`` (e.g. "motion-code").
    """
    missing = [k for k in ["params", *need] if k not in arrays]
    if missing:
        raise KinesicsError(f"{what} arrays are missing {', '.join(missing)}")
    try:
        params = json.loads(str(arrays["params"]))
    except ValueError as exc:
        raise KinesicsError(f"{what} parameters are damaged ({exc})") from None
    if not isinstance(params, dict) or params.pop("format", None) != fmt:
        raise KinesicsError(f"{what} arrays are of an unknown format version")
    return params
