"""Generate (stub)."""

from __future__ import annotations

from ..jobs import stage_function
from ._base import Panel, StageControls, stage_runner


class GeneratePanel(Panel):
    name = "generate"
    label = "Generate"
    view = None

    def build(self) -> None:
        self.controls = StageControls(
            self, "generate", stage_runner(self, "generate", lambda: stage_function("generate"))
        )
