"""Progress bars for long stages, off unless asked for (layer 0: imports nothing of isci).

Library code reports progress without knowing whether anyone watches::

    from isci import progress

    with progress.bar(total=K, desc="fingerprint table", unit="cell") as b:
        for chunk in chunks:
            ...
            b.update(len(chunk))

    for s in progress.wrap(seeds, desc="screening layouts", unit="layout"):
        ...

What is shown is decided once per process by :func:`configure` (the CLI calls it from
``--progress`` / ``--no-progress``; default ``"auto"``: a bar only when stderr is a
terminal). Library use without :func:`configure` shows nothing. When no bar is shown,
``tqdm`` is not imported and :func:`bar` costs one attribute lookup per ``update``.

A caller that wants the numbers instead of a bar (a GUI, a log) passes ``callback``:
``callback(done, total, desc)`` is called on every update, bar or no bar.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

__all__ = ["configure", "mode", "enabled", "bar", "start", "wrap", "MODES"]

T = TypeVar("T")

#: ``"auto"``: bars when stderr is a terminal; ``"on"``: always (``--progress``);
#: ``"off"``: never (``--no-progress``, and the library default).
MODES = ("auto", "on", "off")

_mode = "off"

Callback = Callable[[int, "int | None", str], None]


def configure(new_mode: str) -> str:
    """Set the process-wide progress mode (one of :data:`MODES`); return the previous one."""
    global _mode
    if new_mode not in MODES:
        raise ValueError(f"progress mode must be one of {MODES}, got {new_mode!r}")
    old, _mode = _mode, new_mode
    return old


def mode() -> str:
    """The current progress mode."""
    return _mode


def enabled() -> bool:
    """True when bars are shown: mode ``"on"``, or ``"auto"`` with stderr a terminal."""
    if _mode == "on":
        return True
    if _mode == "auto":
        try:
            return sys.stderr.isatty()
        except (AttributeError, ValueError):  # closed or replaced stderr
            return False
    return False


class _Silent:
    """Stands in for a tqdm bar when none is shown; counts and forwards to the callback."""

    def __init__(self, total: int | None, desc: str, callback: Callback | None):
        self.total, self.desc, self.n, self._cb = total, desc, 0, callback

    def update(self, n: int = 1) -> None:
        self.n += n
        if self._cb is not None:
            self._cb(self.n, self.total, self.desc)

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:  # tqdm API
        pass

    def close(self) -> None:
        pass


class _Bar(_Silent):
    def __init__(self, total: int | None, desc: str, unit: str, callback: Callback | None, leave: bool):
        super().__init__(total, desc, callback)
        from tqdm import tqdm

        self._tqdm = tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=leave, dynamic_ncols=True)

    def update(self, n: int = 1) -> None:
        super().update(n)
        self._tqdm.update(n)

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self._tqdm.set_postfix_str(s, refresh=refresh)

    def close(self) -> None:
        self._tqdm.close()


def start(total: int | None = None, desc: str = "", unit: str = "it", *, callback: Callback | None = None,
          show: bool | None = None, leave: bool = False) -> Any:
    """A bar (or its silent stand-in) for code that cannot use a ``with`` block; the caller
    calls ``.update(n)`` and finally ``.close()``. Arguments as :func:`bar`."""
    if enabled() if show is None else show:
        return _Bar(total, desc, unit, callback, leave)
    return _Silent(total, desc, callback)


@contextlib.contextmanager
def bar(total: int | None = None, desc: str = "", unit: str = "it", *, callback: Callback | None = None,
        show: bool | None = None, leave: bool = False) -> Iterator[Any]:
    """A progress bar on stderr for a stage of ``total`` steps (or a silent stand-in).

    Parameters
    ----------
    total : int, optional
        Number of steps (``None``: unknown, the bar counts without an ETA).
    desc, unit : str
        Label of the stage and of one step.
    callback : callable, optional
        ``callback(done, total, desc)`` after every ``update``.
    show : bool, optional
        Force the bar on or off; default :func:`enabled`.
    leave : bool
        Keep the finished bar on the terminal.
    """
    b = start(total, desc, unit, callback=callback, show=show, leave=leave)
    try:
        yield b
    finally:
        b.close()


def wrap(iterable: Iterable[T], total: int | None = None, desc: str = "", unit: str = "it", *,
         callback: Callback | None = None, show: bool | None = None) -> Iterator[T]:
    """Iterate ``iterable`` with a progress bar (:func:`bar`); ``total`` defaults to ``len()``."""
    if total is None:
        try:
            total = len(iterable)  # type: ignore[arg-type]
        except TypeError:
            total = None
    with bar(total, desc, unit, callback=callback, show=show) as b:
        for x in iterable:
            yield x
            b.update(1)
