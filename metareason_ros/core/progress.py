"""Progress for long work: a tqdm bar on a terminal, one line per finished stage elsewhere.

A bar redrawn with carriage returns is what a person at a terminal wants; in a redirected log
(`metareason train ... > log`, CI, a cluster job) it would leave thousands of frames, so off a
terminal the stage prints one line when it finishes: what, how many, how long.
"""
from __future__ import annotations

import sys
import time


class StageLine:
    """tqdm's ``update`` / ``set_postfix`` / ``close`` as one line on stderr at ``close``."""

    def __init__(self, total=None, desc: str = "", unit: str = "it", stream=None):
        self.total, self.desc, self.unit = total, desc, unit
        self.n, self.postfix, self._closed = 0, {}, False
        self._t0 = time.monotonic()
        self._stream = stream or sys.stderr

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix(self, **kw) -> None:
        self.postfix = kw

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        of = f"/{self.total}" if self.total is not None else ""
        extra = "".join(f", {k} {v}" for k, v in self.postfix.items())
        print(f"{self.desc or 'done'}: {self.n}{of} {self.unit} in "
              f"{time.monotonic() - self._t0:.1f} s{extra}", file=self._stream, flush=True)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def progress(total=None, desc: str = "", unit: str = "it", enabled: bool = True,
             leave: bool = True):
    """A progress handle (``update``, ``set_postfix``, ``close``), or None when disabled: a
    tqdm bar when stderr is a terminal, else a :class:`StageLine`."""
    if not enabled:
        return None
    if sys.stderr.isatty():
        from tqdm import tqdm  # tqdm: only on a terminal

        return tqdm(total=total, desc=desc, unit=unit, leave=leave, dynamic_ncols=True)
    return StageLine(total, desc, unit)
