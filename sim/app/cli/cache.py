"""``costaware cache``: the cost-map cache (:mod:`planner.maps.cache`): its maps, sizes, last use and
policy, or clear it."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sim.app.cli.args import Parser
from sim.app.cli.errors import UsageError

__all__ = ["cmd_cache_clear", "cmd_cache_list", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    a = sub.add_parser("cache", help="list or clear the cost-map cache")
    cs = a.add_subparsers(dest="action", required=True, parser_class=Parser)
    c = cs.add_parser("list", help="cached maps, their sizes and last use, and the cache policy")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_cache_list)
    c = cs.add_parser("clear", help="remove every cached map")
    c.set_defaults(func=cmd_cache_clear)


def _folder() -> Path:
    """The cache folder (:func:`planner.maps.cache.cache_dir`); a UsageError when the environment gives none."""
    from planner.maps.cache import cache_choice

    folder, why = cache_choice()
    if folder is None:
        raise UsageError(f"cache: {why}")
    return folder


def cmd_cache_list(args: argparse.Namespace) -> int:
    from planner.maps.cache import cache_entries, cache_policy

    folder = _folder()
    rows = cache_entries()
    max_entry, max_total = cache_policy()
    if args.json:
        print(
            json.dumps(
                {"dir": str(folder), "max_entry_bytes": max_entry, "max_total_bytes": max_total, "entries": rows}
            )
        )
        return 0
    total = sum(r["size_bytes"] for r in rows)
    print(
        f"{folder}: {len(rows)} cost maps, {total / 1e6:.1f} MB (limits: {max_entry / 1e6:g} MB per map, "
        f"{max_total / 1e6:g} MB in all)"
    )
    for r in rows:
        used = time.strftime("%Y-%m-%d %H:%M", time.localtime(r["last_used"]))
        print(f"  {r['size_bytes'] / 1e6:8.1f} MB  {used}  {Path(r['path']).name}  {r['describes'] or ''}")
    return 0


def cmd_cache_clear(args: argparse.Namespace) -> int:
    from planner.maps.cache import clear_cache

    folder = _folder()
    n, freed = clear_cache()
    print(f"{folder}: removed {n} files, {freed / 1e6:.1f} MB")
    return 0
