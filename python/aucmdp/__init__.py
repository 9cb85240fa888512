"""aucmdp: coordinated-MDP resource allocation from Python.

Scenario files, population draws, each patient's solved MDP (V, regret and
Q as numpy arrays), every mechanism on a bid matrix, the simulator, the
exact optimum and the Lagrangian bound: each returns the document the
``scenario`` command prints with ``--json``, as Python objects. Errors are
``aucmdp.Error`` (a ``ValueError``) with the command line's one-line
message.

The PettingZoo environment is ``aucmdp.env.WardEnv``; the paper's bid as an
actor is ``aucmdp.policies.regret``.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any

from . import _aucmdp
from ._aucmdp import (
    Error,
    Population,
    Scenario,
    Solution,
    bound,
    inspect,
    mechanisms,
    optimum,
    simulate,
)

__all__ = [
    "Error",
    "Population",
    "Scenario",
    "Solution",
    "allocate",
    "bound",
    "inspect",
    "mechanisms",
    "optimum",
    "simulate",
]


def _cell(x: Any) -> Any:
    """One bid as the bid matrix's JSON holds it: None (or NaN) for no bid."""
    if x is None:
        return None
    x = float(x)
    return None if math.isnan(x) else x


def allocate(mechanism: str, bids: Any, name: str = "<bids>") -> dict:
    """``scenario allocate --mechanism NAME FILE --json``.

    ``bids`` is a path to a bid matrix file, or the matrix itself: a dict
    as the file holds it (``{"bids": [[...], ...], "attributes": [...]}``),
    or a list of rows / a 2-D array (patients by resources), with None or
    NaN for no bid. ``name`` stands for the file in error messages when
    the matrix is given directly.
    """
    if isinstance(bids, (str, os.PathLike)):
        return _aucmdp.allocate_file(mechanism, os.fspath(bids))
    if isinstance(bids, dict):
        doc = bids
    else:
        doc = {"bids": [[_cell(x) for x in row] for row in bids]}
    # allow_nan: a non-finite amount reaches the parser, which refuses it
    # by name as the command line does.
    text = json.dumps(doc, allow_nan=True, default=_plain)
    return _aucmdp.allocate_text(mechanism, text, name)


def _plain(x: Any) -> Any:
    """numpy values as JSON's: arrays as lists, scalars as numbers."""
    if hasattr(x, "tolist"):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not a JSON value")
