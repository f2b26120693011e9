"""The progress bar of long work (a run, a replay, a sweep, a fit): one look everywhere, on stderr, with an
ETA; nothing at all when it is off.

    with progress(total=2520, unit="sim-s", desc="LP1", enabled=show) as bar:
        ...
        bar.to(t)            # the position now (whole units); or bar.add(1)
"""
from __future__ import annotations

import sys


class _Off:
    n = 0

    def to(self, n) -> None:
        pass

    def add(self, n=1) -> None:
        pass

    def note(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _Bar(_Off):
    def __init__(self, total, unit, desc, initial, mininterval):
        from tqdm import tqdm
        self._bar = tqdm(total=total, initial=initial, unit=unit, desc=desc, file=sys.stderr, dynamic_ncols=True,
                         mininterval=mininterval)

    @property
    def n(self):
        return self._bar.n

    def to(self, n) -> None:
        n = round(n)
        if n != self._bar.n:
            self._bar.update(n - self._bar.n)

    def add(self, n=1) -> None:
        self._bar.update(n)

    def note(self, text: str) -> None:
        self._bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        self._bar.close()


def progress(total, *, unit: str = "sim-s", desc: str = "", initial: int = 0, enabled: bool = True,
             mininterval: float = 0.5):
    """A progress bar to `total` (round numbers), or one that shows nothing (`enabled` False)."""
    if not enabled:
        return _Off()
    return _Bar(round(total), unit, desc, round(initial), mininterval)
