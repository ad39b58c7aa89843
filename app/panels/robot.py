"""Robot (stub)."""

from __future__ import annotations

from ..jobs import stage_function
from ._base import Panel, StageControls, stage_runner


class RobotPanel(Panel):
    name = "robot"
    label = "Robot"
    view = "robot"

    def build(self) -> None:
        self.controls = StageControls(
            self, "plan", stage_runner(self, "plan", lambda: stage_function("plan"))
        )
