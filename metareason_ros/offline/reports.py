"""Writing reports: standard JSON (NaN and inf as null, numpy values as plain numbers).

Every study, evaluation and benchmark writes its JSON through these, so a report read back by
the doc renderer or another tool is plain JSON.
"""
from __future__ import annotations

import json
import math


def finite(o):
    """NaN/inf -> None, recursively, so the JSON is standard."""
    if isinstance(o, dict):
        return {k: finite(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [finite(v) for v in o]
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def dump_json(obj) -> str:
    def default(o):
        if hasattr(o, "tolist"):
            return o.tolist()
        if hasattr(o, "item"):
            return o.item()
        raise TypeError(type(o))

    return json.dumps(obj, default=default, allow_nan=False, indent=None)


def emit_json(obj, out: str | None = None) -> str:
    """Print ``obj`` as one JSON line (the benchmarks' output) and also write it to ``out``."""
    text = dump_json(obj)
    print(text)
    if out:
        with open(out, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    return text
