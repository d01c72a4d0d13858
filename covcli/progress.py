"""Progress on a terminal, drawn by rich (installed with typer): a live status line, a bar, or a
block of lines redrawn in place. Nothing is drawn when standard error is not a terminal (logs,
pipes, CI) or when the user asked for quiet; the callers then print plain lines, if anything.
"""

from __future__ import annotations

import sys


def on_terminal() -> bool:
    return bool(getattr(sys.stderr, "isatty", lambda: False)())


def stderr_console():
    """A rich console on standard error that prints text as given (no markup, no highlighting)."""
    from rich.console import Console

    return Console(file=sys.stderr, highlight=False, markup=False)


class _Drawing:
    """What the live widgets share: a rich Live or Progress being drawn (or None), lines printed
    above it, and stopping it."""

    _drawing = None

    def print(self, line: str) -> None:
        """A line that stays, printed above what is drawn (or plainly when nothing is)."""
        if self._drawing is not None:
            self._drawing.console.print(line)
        else:
            print(line, file=sys.stderr, flush=True)

    def close(self) -> None:
        if self._drawing is not None:
            self._drawing.stop()
            self._drawing = None


class LiveLines(_Drawing):
    """Lines of text redrawn in place (rich Live): a status line, or one line per robot."""

    def __init__(self, enabled: bool = True):
        self.enabled = enabled and on_terminal()

    def show(self, *lines: str) -> None:
        if not self.enabled:
            return
        from rich.live import Live
        from rich.text import Text

        text = Text("\n".join(lines))
        if self._drawing is None:
            self._drawing = Live(text, console=stderr_console(), refresh_per_second=8, transient=True)
            self._drawing.start()
        else:
            self._drawing.update(text)


class Bar(_Drawing):
    """A progress bar with done/total, a description and the time left (rich Progress)."""

    def __init__(self, total: int, description: str = "", enabled: bool = True):
        self.enabled = enabled and on_terminal()
        if self.enabled:
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

            self._drawing = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                                     TimeRemainingColumn(), console=stderr_console(), transient=False)  # fmt: skip
            self._task = self._drawing.add_task(description, total=total)
            self._drawing.start()

    def update(self, done: int, description: str | None = None) -> None:
        if self._drawing is not None:
            self._drawing.update(
                self._task, completed=done, **({"description": description} if description else {})
            )
