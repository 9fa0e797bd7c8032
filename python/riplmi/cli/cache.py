"""``riplmi cache info|clear``: the certificate cache (:mod:`riplmi._util.cache`)."""

from __future__ import annotations

import argparse
import json
import sys

from riplmi._util import cache


def _size(n: int) -> str:
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return f"{n} B"  # pragma: no cover


def cache_info(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi cache info``: where the cache is, its entries and their size."""
    i = cache.info()
    if args.json:
        out.write(json.dumps(i) + "\n")
    else:
        state = "on" if i["enabled"] else "off (RIPLMI_NO_CACHE)"
        out.write(f"certificate cache: {i['dir']}\n  {i['entries']} entries, {_size(i['bytes'])}; {state}\n")
    return 0


def cache_clear(args: argparse.Namespace, out=sys.stdout) -> int:
    """``riplmi cache clear``: remove every entry."""
    i = cache.clear()
    out.write(f"certificate cache: removed {i['entries']} entries ({_size(i['bytes'])}) from {i['dir']}\n")
    return 0
