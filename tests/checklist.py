"""The checklist of the scripts ``.ci/run`` runs after ``make test`` (the image and the
browser checks): each check is a function returning a detail line or raising; it is
printed PASS or FAIL with its time, and the closing line counts them.

Standard library only: the image check runs on the system Python.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

#: (name, passed, seconds, detail) of every check run so far.
results: list[tuple[str, bool, float, str]] = []


def check(name: str, fn: Callable[[], str | None]) -> bool:
    """Run ``fn`` as the check ``name``: passed unless it raises; print the outcome."""
    t0 = time.monotonic()
    try:
        detail, ok = fn() or "", True
    except Exception as exc:
        detail, ok = f"{type(exc).__name__}: {exc}", False
    dt = time.monotonic() - t0
    results.append((name, ok, dt, detail))
    print(f"{'PASS' if ok else 'FAIL'}  {name}  [{dt:.1f} s]{'  ' + detail if detail else ''}")
    sys.stdout.flush()
    return ok
