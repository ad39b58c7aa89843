"""One small callback type for long work.

Stages call ``progress(ProgressEvent(...))`` as they go; the CLI turns the
events into a tqdm bar and the app into a viser progress bar.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass


@dataclass(frozen=True)
class ProgressEvent:
    """Where a stage stands.

    Attributes:
        stage: Stage name, e.g. ``"reconstruct"``.
        done: Units finished so far.
        total: Units in all (0 when unknown).
        message: Short human-readable note about the current step.
    """

    stage: str
    done: float
    total: float
    message: str = ""

    @property
    def fraction(self) -> float:
        """Done over total in [0, 1]; 0 when the total is unknown."""
        return 0.0 if self.total <= 0 else min(1.0, max(0.0, self.done / self.total))


ProgressFn = Callable[[ProgressEvent], None]


def report(
    progress: ProgressFn | None, stage: str, done: float, total: float, message: str = ""
) -> None:
    """Send one event if anyone listens."""
    if progress is not None:
        progress(ProgressEvent(stage, done, total, message))


@contextmanager
def tqdm_progress(desc: str) -> Iterator[ProgressFn]:
    """A :data:`ProgressFn` that drives one tqdm bar on stderr."""
    from tqdm import tqdm

    bar = tqdm(total=0, desc=desc, unit="", dynamic_ncols=True, leave=True)

    def on_event(event: ProgressEvent) -> None:
        if event.total and bar.total != event.total:
            bar.total = event.total
        bar.n = event.done
        if event.message:
            bar.set_postfix_str(event.message, refresh=False)
        bar.refresh()

    try:
        yield on_event
    finally:
        bar.close()
