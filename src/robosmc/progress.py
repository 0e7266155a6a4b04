"""Progress on stderr for the long commands (``paper``, ``run``, ``sweep``, ``tune``).

One helper, :class:`Progress` (and :func:`track` for a loop over an iterable):

- status lines (:meth:`Progress.say`) go to stderr unless the caller asked for quiet
  (the CLI's ``--quiet``);
- the live bar (:meth:`Progress.advance`, drawn by ``rich``) and the per-step notes appear
  only on a terminal: redirected to a file or a pipe, stderr gets the status lines alone.

Nothing is printed to stdout: the commands' tables stay clean for a pipe.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from types import TracebackType
from typing import TextIO, TypeVar

T = TypeVar("T")


class Progress:
    """A status printer with an optional live bar, used as a context manager.

    Parameters
    ----------
    label : str
        The bar's description, e.g. ``"robosmc paper"``.
    total : int, optional
        Steps to completion; None draws no bar (status lines only).
    enabled : bool
        False prints nothing at all (``--quiet``).
    stream : text stream, optional
        Where to print (default: ``sys.stderr`` at the time of the call).
    completed : int
        Steps already done (a resumed study).

    Examples
    --------
    >>> import io
    >>> buf = io.StringIO()
    >>> with Progress("demo", total=2, stream=buf) as p:
    ...     p.say("starting")
    ...     p.advance(note="one")
    ...     p.advance(note="two")
    >>> buf.getvalue()  # not a terminal: the status line alone
    'starting\\n'
    """

    def __init__(
        self,
        label: str,
        total: int | None = None,
        *,
        enabled: bool = True,
        stream: TextIO | None = None,
        completed: int = 0,
    ):
        self.label = label
        self.total = total
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.completed = completed
        self.live = bool(enabled and total is not None and _isatty(self.stream))
        self._bar = None
        self._task = None

    def __enter__(self) -> Progress:
        if self.live:
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )
            from rich.progress import Progress as RichProgress

            self._bar = RichProgress(
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TimeRemainingColumn(),
                console=Console(file=self.stream),
            )
            self._bar.start()
            self._task = self._bar.add_task(self.label, total=self.total, completed=self.completed)
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def say(self, text: str) -> None:
        """A status line (printed unless quiet; above the bar on a terminal)."""
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.console.print(text, markup=False, highlight=False)
        else:
            print(text, file=self.stream, flush=True)

    def advance(self, steps: int = 1, note: str = "") -> None:
        """Count ``steps`` more done; ``note`` is printed above the bar (terminal only)."""
        self.completed += steps
        if self._bar is None:
            return
        if note:
            self._bar.console.print(note, markup=False, highlight=False)
        self._bar.update(self._task, advance=steps)


def track(
    items: Iterable[T],
    label: str,
    *,
    total: int | None = None,
    enabled: bool = True,
    stream: TextIO | None = None,
) -> Iterator[T]:
    """Iterate over ``items`` with a :class:`Progress` bar (``total`` defaults to ``len``).

    Examples
    --------
    >>> list(track([1, 2, 3], "demo", enabled=False))
    [1, 2, 3]
    """
    if total is None and hasattr(items, "__len__"):
        total = len(items)  # type: ignore[arg-type]
    with Progress(label, total, enabled=enabled, stream=stream) as bar:
        for item in items:
            yield item
            bar.advance()


def _isatty(stream: TextIO) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False
