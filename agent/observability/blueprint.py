"""The dashboard's layout, set from code (the same for live, replay and screenshots).

    +----------------------------+--------------------------+
    |  3D: leader, drones, | map | formation error          |
    |  slots, trails,      |     | velocity  | command      |
    |  links               |     | Φ̂         | d̂            |
    +----------------------------+ s         | u_sw         |
    |  drones: mode, battery ... | loop jitter | link age   |
    +----------------------------+                          |
    |  text log (transitions)    |                          |
    +----------------------------+--------------------------+

Every time-series view has a metric's subtree as origin (series/<metric>), so every drone that
appears later is included without re-sending the blueprint (agent/observability/rrd.py).
"""

from __future__ import annotations

from typing import Any

METRIC_VIEWS: tuple[tuple[str, str], ...] = (
    ("velocity", "velocity (m/s)"),
    ("command", "command (m/s)"),
    ("phi", "Φ̂ diagonal"),
    ("d_hat", "d̂"),
    ("s", "sliding variable s"),
    ("u_sw", "switching term"),
    ("jitter_ms", "loop jitter (ms)"),
    ("link_age_ms", "link age (ms)"),
)


def dashboard_blueprint(collapse_panels: bool = False, window: tuple[float, float] | None = None) -> Any:
    """collapse_panels: time and side panels folded (screenshots); the time cursor follows the newest data.

    `window` (wall-clock seconds, a replay's formation phase): every plot shows that span and the time
    panel selects it, instead of the whole flight squeezed together with take-off and landing."""
    import rerun.blueprint as rrb

    ranges = None
    if window is not None:
        ranges = rrb.VisibleTimeRange("wall", start=rrb.TimeRangeBoundary.absolute(seconds=window[0]),
                                      end=rrb.TimeRangeBoundary.absolute(seconds=window[1]))

    def ts(metric: str, name: str) -> Any:
        return rrb.TimeSeriesView(origin=f"/series/{metric}", name=name, time_ranges=ranges)

    pairs = [rrb.Horizontal(ts(*METRIC_VIEWS[k]), ts(*METRIC_VIEWS[k + 1])) for k in range(0, len(METRIC_VIEWS), 2)]
    right = rrb.Vertical(ts("formation_error", "formation error (m)"), *pairs, row_shares=[1.3, 1, 1, 1, 1])
    left = rrb.Vertical(
        rrb.Horizontal(rrb.Spatial3DView(origin="/world", name="swarm (NED)"),
                       rrb.MapView(origin="/map", name="map"), column_shares=[3, 2]),
        rrb.TextDocumentView(origin="/status", name="drones"),
        rrb.TextLogView(origin="/log", name="transitions, warnings and faults"),
        row_shares=[3, 1.2, 1])
    return rrb.Blueprint(rrb.Horizontal(left, right, column_shares=[3, 2]),
                         # "following": live data and a replayed file both open at their latest time.
                         rrb.TimePanel(state="collapsed" if collapse_panels else "expanded", timeline="wall",
                                       play_state="following" if window is None else "paused"),
                         rrb.SelectionPanel(state="collapsed"),
                         rrb.BlueprintPanel(state="collapsed"),
                         collapse_panels=collapse_panels)


def save_blueprint(path: str, collapse_panels: bool = False) -> str:
    """The blueprint as an .rbl file (the rerun CLI takes it next to an .rrd)."""
    from agent.observability.rrd import APP_ID

    dashboard_blueprint(collapse_panels).save(APP_ID, path)
    return path
