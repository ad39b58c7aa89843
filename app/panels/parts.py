"""Parts (stub)."""

from __future__ import annotations

from ..jobs import stage_function
from ._base import Panel, StageControls, stage_runner


class PartsPanel(Panel):
    name = "parts"
    label = "Parts"
    view = "scan"

    def build(self) -> None:
        self.controls = StageControls(
            self,
            "reconstruct",
            stage_runner(self, "reconstruct", lambda: stage_function("reconstruct")),
        )
