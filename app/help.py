"""Each tab's "How to", kept as Markdown in the repository's ``static/help/``.

The text lives outside the code so that it is edited (and reviewed) as prose,
one file per tab named by the panel's ``name`` (``tasks`` for the task picker).
It opens in a modal for the browser that asked, so the tabs' widgets stay the
only text in them.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import viser


def _static_dir() -> Path:
    """``static/`` of the checkout (an editable install), else the one a wheel installed."""
    checkout = Path(__file__).resolve().parents[1] / "static"
    installed = Path(sys.prefix) / "share" / "r2r2r" / "static"
    return checkout if checkout.is_dir() or not installed.is_dir() else installed


STATIC_DIR = _static_dir()
HELP_DIR = STATIC_DIR / "help"


def help_text(name: str) -> str:
    """The Markdown help of the tab ``name`` (``static/help/<name>.md``).

    Raises:
        FileNotFoundError: No such file: the checkout is incomplete (a bug, not a user error).
    """
    return (HELP_DIR / f"{name}.md").read_text(encoding="utf-8")


def show_help(gui: viser.GuiApi, name: str, title: str) -> None:
    """Open the tab's help in a modal with a Close button."""
    with gui.add_modal(f"How to: {title}") as modal:
        gui.add_markdown(help_text(name))
        gui.add_button("Close").on_click(lambda _: modal.close())


def add_help(gui: viser.GuiApi, name: str, title: str) -> viser.GuiButtonHandle:
    """Add a "How to" button where the GUI is being built; it opens :func:`show_help`.

    The modal opens in the browser whose button was clicked (in every one when the
    click has no client, as when a test calls the callback).
    """
    help_text(name)  # a missing file fails when the tab is built, not on the first click
    button = gui.add_button("How to", icon=viser.Icon.HELP_CIRCLE, color="gray")

    def on_click(event: Any) -> None:
        client = getattr(event, "client", None)
        show_help(client.gui if client is not None else gui, name, title)

    button.on_click(on_click)
    return button
