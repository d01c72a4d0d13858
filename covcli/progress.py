"""Progress on a terminal, drawn by rich (installed with typer): a live status line, a bar, or a
block of lines redrawn in place. Nothing is drawn when standard error is not a terminal (logs,
pipes, CI) or when the user asked for quiet; the callers then print plain lines, if anything.
"""

from __future__ import annotations

import sys


def on_terminal() -> bool:
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


def _console():
    from rich.console import Console

    return Console(file=sys.stderr, highlight=False, markup=False)


class LiveLines:
    """Lines of text redrawn in place (rich Live): a status line, or one line per robot."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled and on_terminal()
        self._live = None
        self._console = None

    def show(self, *lines: str) -> None:
        if not self.enabled:
            return
        from rich.live import Live
        from rich.text import Text

        text = Text("\n".join(lines))
        if self._live is None:
            self._console = _console()
            self._live = Live(text, console=self._console, refresh_per_second=8, transient=True)
            self._live.start()
        else:
            self._live.update(text)

    def print(self, line: str) -> None:
        """A line that stays, printed above the live lines (or plainly without them)."""
        if self._live is not None:
            self._console.print(line)
        else:
            print(line, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._live is not None:
            self._live.stop()
            self._live = None


class Bar:
    """A progress bar with done/total, a description and the time left (rich Progress)."""

    def __init__(self, total: int, description: str = "", enabled: bool = True):
        self.enabled = enabled and on_terminal()
        self._progress = None
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._progress = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                      TimeRemainingColumn(), console=_console(), transient=False)  # fmt: skip
            self._task = self._progress.add_task(description, total=total)
            self._progress.start()

    def update(self, done: int, description: str | None = None) -> None:
        if self._progress is not None:
            self._progress.update(
                self._task, completed=done, **({"description": description} if description else {})
            )

    def print(self, line: str) -> None:
        if self._progress is not None:
            self._progress.console.print(line)
        else:
            print(line, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None
