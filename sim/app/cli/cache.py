"""``costaware cache``: the cost-map cache (:mod:`planner.maps.cache`): its maps, sizes, last use and
policy, or clear it."""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from sim.app.cli.args import Parser

__all__ = ["cmd_cache_clear", "cmd_cache_list", "register"]


def register(sub: argparse._SubParsersAction) -> None:
    a = sub.add_parser("cache", help="list or clear the cost-map cache")
    cs = a.add_subparsers(dest="action", required=True, parser_class=Parser)
    c = cs.add_parser("list", help="cached maps, their sizes and last use, and the cache policy")
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=cmd_cache_list)
    c = cs.add_parser("clear", help="remove every cached map")
    c.set_defaults(func=cmd_cache_clear)


def cmd_cache_list(args: argparse.Namespace) -> int:
    from planner.maps.cache import cache_dir, cache_entries, cache_policy

    rows = cache_entries()
    max_entry, max_total = cache_policy()
    if args.json:
        print(
            json.dumps(
                {"dir": str(cache_dir()), "max_entry_bytes": max_entry, "max_total_bytes": max_total, "entries": rows}
            )
        )
        return 0
    total = sum(r["size_bytes"] for r in rows)
    print(
        f"{cache_dir()}: {len(rows)} cost maps, {total / 1e6:.1f} MB (limits: {max_entry / 1e6:g} MB per map, "
        f"{max_total / 1e6:g} MB in all)"
    )
    for r in rows:
        used = time.strftime("%Y-%m-%d %H:%M", time.localtime(r["last_used"]))
        print(f"  {r['size_bytes'] / 1e6:8.1f} MB  {used}  {Path(r['path']).name}  {r['describes'] or ''}")
    return 0


def cmd_cache_clear(args: argparse.Namespace) -> int:
    from planner.maps.cache import cache_dir, clear_cache

    n, freed = clear_cache()
    print(f"{cache_dir()}: removed {n} files, {freed / 1e6:.1f} MB")
    return 0
