"""The build report: a JSON document of what was built and measured."""

from __future__ import annotations

import json
from typing import Any


def to_json(report: dict[str, Any]) -> bytes:
    """Stable, human-readable JSON (keys in insertion order, floats rounded for reading)."""
    return (json.dumps(_round(report), indent=2, ensure_ascii=False) + "\n").encode("utf-8")


def _round(x: Any) -> Any:
    if isinstance(x, float):
        return float(f"{x:.6g}")
    if isinstance(x, dict):
        return {k: _round(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_round(v) for v in x]
    return x
