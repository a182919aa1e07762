"""The legend of the scene: every drawn fixture and marker, with its colour and state.

:func:`legend_html` renders a small HTML table for the panel (viser's ``add_html``): a colour
swatch, the name, what it is and its state — for a fixture one of *off* (not active in this
phase), *active*, *near* (the tool is at its border: the force acts) and *violated* (see
:mod:`hapto_sim.ui.fixture_view`); for the device's markers (stylus, workspace, force arrow,
hand gizmo) what they show.
"""

from __future__ import annotations

import html
from collections.abc import Iterable
from dataclasses import dataclass

from hapto_sim.ui.fixture_view import COLOURS, FixtureState, FixtureView
from hapto_sim.ui.stylus_view import FORCE_COLOUR, STYLUS_COLOUR, WORKSPACE_COLOUR

#: Colour of the captured-point markers.
CAPTURE_COLOUR = (250, 60, 160)

_STATE_TEXT = {
    FixtureState.OFF: "off (not in this phase)",
    FixtureState.ACTIVE: "active",
    FixtureState.NEAR: "near (force acting)",
    FixtureState.VIOLATED: "violated",
}


@dataclass(frozen=True)
class LegendRow:
    """One legend line."""

    colour: tuple[int, int, int]
    name: str
    what: str
    state: str


def fixture_rows(view: FixtureView | None) -> list[LegendRow]:
    """A row per drawn fixture, with its current colour and state."""
    if view is None:
        return []
    rows = []
    for name in view.nodes:
        state = view.states.get(name, FixtureState.ACTIVE)
        rows.append(LegendRow(view.colour(name), name, view.kind_label(name), _STATE_TEXT[state]))
    return rows


def device_rows(captured: bool = False) -> list[LegendRow]:
    """The device's markers (and the captured points, when there are any)."""
    rows = [
        LegendRow(STYLUS_COLOUR, "stylus", "the haptic device's pen (follows your hand)", "—"),
        LegendRow(WORKSPACE_COLOUR, "workspace", "the device's reach, wire box", "—"),
        LegendRow(FORCE_COLOUR, "force", "haptic force on the stylus, arrow", "—"),
        LegendRow((230, 60, 60), "hand", "gizmo: drag its arrows (offset from the tool)", "—"),
    ]
    if captured:
        rows.append(LegendRow(CAPTURE_COLOUR, "captured", "points from the Stylus button", "—"))
    return rows


def legend_html(rows: Iterable[LegendRow]) -> str:
    """An HTML table: swatch, name, what, state."""
    cells = []
    for r in rows:
        swatch = (
            f'<span style="display:inline-block;width:0.9em;height:0.9em;border-radius:2px;'
            f'background:rgb{r.colour};border:1px solid #555"></span>'
        )
        cells.append(
            f"<tr><td>{swatch}</td><td><b>{html.escape(r.name)}</b></td>"
            f"<td>{html.escape(r.what)}</td><td>{html.escape(r.state)}</td></tr>"
        )
    head = "<tr><th></th><th>name</th><th>what</th><th>state</th></tr>"
    return (
        '<table style="font-size:0.8em;border-collapse:collapse;width:100%">'
        f"{head}{''.join(cells)}</table>"
    )


def state_key_html() -> str:
    """The colour key of the fixture states (guidance / keep-out)."""
    parts = []
    for state in FixtureState:
        g, f = COLOURS[("guidance", state)], COLOURS[("forbidden", state)]
        parts.append(
            f'<span style="background:rgb{g};padding:0 0.4em">&nbsp;</span>'
            f'<span style="background:rgb{f};padding:0 0.4em">&nbsp;</span> {state.value}'
        )
    return '<div style="font-size:0.8em">' + " &nbsp; ".join(parts) + "</div>"
