"""Grasps (stub)."""

from __future__ import annotations

from ..jobs import stage_function
from ._base import Panel, StageControls, stage_runner


class GraspsPanel(Panel):
    name = "grasps"
    label = "Grasps"
    view = "grasps"

    def build(self) -> None:
        self.controls = StageControls(
            self, "plan", stage_runner(self, "plan", lambda: stage_function("plan"))
        )
