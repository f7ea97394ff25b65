"""Names safe in a file name, an entity path and an AnyValues field: what a recording builds from free text
(scenario and planner names, summary keys)."""

from __future__ import annotations

import re

__all__ = ["slug"]


def slug(text: str) -> str:
    """``text`` with every run of characters other than letters, digits, ``.``, ``_`` and ``-`` made one ``-``."""
    return re.sub(r"[^A-Za-z0-9._-]+", "-", str(text)).strip("-") or "x"
