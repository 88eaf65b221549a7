"""DG parameters per customer, from a CSV or JSON file.

One row (CSV) or object (JSON: a list, or ``{"dgs": [...]}``) per DG:

========================  ========================================================
``bus``                   bus name or index (required)
``id``                    subsystem id (default ``dg1, dg2, ...``)
``tau_s``                 inverter time constant [s] (default: the builder's ``tau_s``)
``kappa_var_per_v2``      droop gain [var / V^2] per phase, or
``rating_var``            reactive rating [var] per phase (kappa then follows from it)
``p_dg_w``                DG active power [W] per phase (default 0; ``p_w`` or ``P``)
``v_ref_v``               voltage reference [V], phase (default: the bus's nominal)
========================  ========================================================

Column names are case-insensitive; ``tau``, ``kappa``, ``rating``, ``P`` (or ``p_w``),
``v_ref`` and ``name`` are accepted for the long names.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from ..exceptions import BadInputError
from ..numerics import input_magnitude_problem

__all__ = ["DG_PARAM_KEYS", "read_dg_params"]

DG_PARAM_KEYS = ("bus", "id", "tau_s", "kappa_var_per_v2", "rating_var", "p_dg_w", "v_ref_v")
# short names accepted for the columns (case-insensitive)
ALIASES = {"tau": "tau_s", "kappa": "kappa_var_per_v2", "rating": "rating_var",
           "p": "p_dg_w", "p_w": "p_dg_w", "v_ref": "v_ref_v", "name": "id"}
_POSITIVE = ("tau_s", "kappa_var_per_v2", "rating_var")


def _value(raw: Any, key: str, where: str) -> float | None:
    if raw is None or (isinstance(raw, str) and raw.strip() == ""):
        return None
    try:
        v = float(raw)
    except (TypeError, ValueError):
        raise BadInputError(f"{where}: {key} = {raw!r} is not a number") from None
    if not math.isfinite(v):
        raise BadInputError(f"{where}: {key} = {raw!r} must be finite")
    if (problem := input_magnitude_problem(v)) is not None:
        raise BadInputError(f"{where}: {key} = {raw!r} {problem}")
    if key in _POSITIVE and v <= 0:
        raise BadInputError(f"{where}: {key} = {raw!r} must be > 0")
    return v


def _row(raw: Mapping[str, Any], where: str) -> dict[str, Any]:
    raw = {ALIASES.get(str(k).strip().lower(), str(k).strip().lower()): v
           for k, v in raw.items()}
    unknown = sorted(set(raw) - set(DG_PARAM_KEYS))
    if unknown:
        raise BadInputError(f"{where}: unknown column(s) {', '.join(map(repr, unknown))} "
                            f"(known: {', '.join(DG_PARAM_KEYS)})")
    bus = raw.get("bus")
    if bus is None or (isinstance(bus, str) and not bus.strip()):
        raise BadInputError(f"{where}: 'bus' is required")
    if isinstance(bus, float) and bus.is_integer():
        bus = int(bus)
    if isinstance(bus, str) and bus.strip().lstrip("-").isdigit():
        bus = int(bus.strip())
    out: dict[str, Any] = {"bus": bus.strip() if isinstance(bus, str) else bus}
    if raw.get("id") not in (None, ""):
        out["id"] = str(raw["id"]).strip()
    for key in DG_PARAM_KEYS[2:]:
        v = _value(raw.get(key), key, where)
        if v is not None:
            out[key] = v
    if "kappa_var_per_v2" in out and "rating_var" in out:
        raise BadInputError(f"{where}: give kappa_var_per_v2 or rating_var, not both")
    return out


def read_dg_params(path: str | Path) -> list[dict[str, Any]]:
    """Read DG parameters (see the module docstring).

    Parameters
    ----------
    path : str or Path
        ``.csv`` or ``.json``.

    Returns
    -------
    list of dict
        One dict per DG with the keys present in the file (numbers as float).

    Raises
    ------
    BadInputError
        Unreadable file, unknown columns, missing bus, non-numeric or non-positive
        values, both kappa and rating for one DG, no rows.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise BadInputError(f"{p}: cannot read ({exc.strerror or exc})") from None
    rows: list[Mapping[str, Any]]
    if p.suffix.lower() == ".json":
        try:
            doc = json.loads(text)
        except json.JSONDecodeError as exc:
            raise BadInputError(f"{p}: not JSON ({exc.msg} at line {exc.lineno})") from None
        if isinstance(doc, dict):
            doc = doc.get("dgs")
        if not isinstance(doc, list) or not all(isinstance(r, dict) for r in doc):
            raise BadInputError(f"{p}: expected a list of objects (or {{'dgs': [...]}})")
        rows = doc
    elif p.suffix.lower() == ".csv":
        reader = csv.DictReader(text.splitlines())
        if reader.fieldnames is None:
            raise BadInputError(f"{p}: empty CSV file")
        rows = [{k.strip(): v for k, v in r.items() if k is not None} for r in reader]
    else:
        raise BadInputError(f"{p}: DG parameters must be a .csv or .json file")
    if not rows:
        raise BadInputError(f"{p}: no DG rows")
    return [_row(r, f"{p} row {i + 1}") for i, r in enumerate(rows)]
