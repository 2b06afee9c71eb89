"""What a team recording looks like: timelines, entity paths, colours, series names, static
entities and the default blueprint. Shared by the recorder and by anything that reads a recording
(tests, the viewer tools), so a name is spelled in one place.

Entity layout (units in the series names; ``<id>`` is a robot id, ``<s>-<r>`` a directed link)::

    world/robots                 Points2D, every robot's head point (m), labelled with its id
    world/headings               Arrows2D, heading of every robot
    world/trails                 LineStrips2D, newest trail segment of every follower
    world/leader_path            LineStrips2D, newest segment of the leader's path
    world/formation/slots        Points2D, desired formation = leader position + offset_m
    world/formation/deviation    LineStrips2D, each follower to its slot
    world/links                  LineStrips2D, graph edges coloured by link health
    errors/<id>                  e_x, e_y (m)          errors/E   E(t) = sum_i |e_xi| + |e_yi| (m)
    torques/<id>                 tau_right, tau_left (N m; index 0 the right wheel)
    control/u|S|rho/<id>         u (m/s^2), sliding variable S, adaptive gain rho
    network/<s>-<r>/latency_ms   one-way latency (ms)   network/<s>-<r>/loss   loss fraction (0..1)
    plant/lateness_ms, plant/overruns
    input_ages/<robot>/<source>  age of the newest input from <source> when <robot> used it (s)
    events                       TextLog
    setup/...                    static: formation offsets, communication graph, scenario TOML

Timelines: ``sim_time`` (duration, s from the start of the run) on every temporal row, and the
timeline every recording opens on (the blueprint's time panel names it), whatever the run's clock;
``wall_time`` (timestamp) as a second timeline on the rows of a wall-clock run.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from formation.scenario import Scenario

APPLICATION_ID = "formation-hil"
SIM_TIME = "sim_time"
WALL_TIME = "wall_time"

# entity paths of the 2D scene
ROBOTS = "world/robots"
HEADINGS = "world/headings"
TRAILS = "world/trails"
LEADER_PATH = "world/leader_path"
SLOTS = "world/formation/slots"
DEVIATION = "world/formation/deviation"
LINKS = "world/links"
EVENTS = "events"
E_TOTAL = "errors/E"

TEAM_VIEW_NAME = "Team (x right, y up; m)"

HEADING_ARROW_M = 0.06  # length of the heading arrows
ROBOT_RADIUS_M = 0.02
SLOT_RADIUS_M = 0.012
TRAIL_RADIUS_M = 0.004
LINK_RADIUS_M = 0.003

# Robot colours avoid pure green / orange / red, which mean link health in the same view.
FOLLOWER_COLOURS = np.array(
    [
        (31, 119, 180, 255),
        (148, 103, 189, 255),
        (23, 190, 207, 255),
        (227, 119, 194, 255),
        (140, 86, 75, 255),
        (188, 189, 34, 255),
        (127, 127, 127, 255),
        (100, 140, 255, 255),
    ],
    dtype=np.uint8,
)
LEADER_COLOUR = np.array((235, 235, 235, 255), dtype=np.uint8)
HEALTH_COLOURS: dict[str, tuple[int, int, int, int]] = {
    "fresh": (40, 200, 60, 255),
    "late": (255, 150, 0, 255),
    "lost": (230, 30, 30, 255),
    "unknown": (110, 110, 110, 255),
}


def link_name(sender: int, receiver: int) -> str:
    return f"{sender}-{receiver}"


def errors_entity(follower: int) -> str:
    return f"errors/{follower}"


def torques_entity(robot: int) -> str:
    return f"torques/{robot}"


def control_entity(quantity: str, follower: int) -> str:
    """``quantity`` in u, S, rho."""
    return f"control/{quantity}/{follower}"


def link_entity(sender: int, receiver: int, quantity: str) -> str:
    """``quantity`` in latency_ms, loss."""
    return f"network/{link_name(sender, receiver)}/{quantity}"


def input_age_entity(robot: int, source: int) -> str:
    return f"input_ages/{robot}/{source}"


def link_series_name(sender: int, receiver: int, quantity: str) -> str:
    return f"{sender}->{receiver} " + ("latency (ms)" if quantity == "latency_ms" else "loss")


def input_age_series_name(robot: int, source: int) -> str:
    return f"{source}->{robot} age (s)"


def robot_colours(n_followers: int) -> np.ndarray:
    """(followers + 1, 4) RGBA: the followers in scenario order, then the leader."""
    colours = np.array([FOLLOWER_COLOURS[i % len(FOLLOWER_COLOURS)] for i in range(n_followers)]).reshape(-1, 4)
    return np.vstack([colours, LEADER_COLOUR[None, :]]).astype(np.uint8)


def series_names(scenario: Scenario) -> dict[str, list[str]]:
    """Legend names of every scalar series a recording of ``scenario`` can hold."""
    edges = scenario.graph.edges()
    names: dict[str, list[str]] = {E_TOTAL: ["E"]}
    for f in (f.id for f in scenario.followers):
        names[errors_entity(f)] = [f"e_x {f}", f"e_y {f}"]
        for q in ("u", "S", "rho"):
            names[control_entity(q, f)] = [f"{q}_x {f}", f"{q}_y {f}"]
    for r in scenario.robot_ids:
        names[torques_entity(r)] = [f"tau_right {r}", f"tau_left {r}"]
    for s, r in edges:
        for q in ("latency_ms", "loss"):
            names[link_entity(s, r, q)] = [link_series_name(s, r, q)]
        names[input_age_entity(r, s)] = [input_age_series_name(r, s)]
    names["plant/lateness_ms"] = ["lateness (ms)"]
    names["plant/overruns"] = ["overruns"]
    return names


def log_static(rec: rr.RecordingStream, scenario: Scenario) -> set[str]:
    """Log the static part of a recording: how the scene entities are drawn, the desired formation,
    the graph, the scenario text and the series names. Returns the entities whose names were sent."""
    robot_ids = scenario.robot_ids
    edges = scenario.graph.edges()
    labels = [str(r) for r in robot_ids]
    colours = robot_colours(len(scenario.followers))
    follower_colours = colours[:-1]
    offsets = np.array([f.offset_m for f in scenario.followers], dtype=float).reshape(-1, 2)
    # 2D views draw y downwards; flip the whole world so the scene reads with y up.
    rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
    rec.log(
        ROBOTS,
        rr.Points2D.from_fields(labels=labels, radii=ROBOT_RADIUS_M, colors=colours, show_labels=True),
        static=True,
    )
    rec.log(HEADINGS, rr.Arrows2D.from_fields(colors=colours, radii=0.004), static=True)
    rec.log(TRAILS, rr.LineStrips2D.from_fields(colors=follower_colours, radii=TRAIL_RADIUS_M), static=True)
    rec.log(LEADER_PATH, rr.LineStrips2D.from_fields(colors=colours[-1:], radii=1.5 * TRAIL_RADIUS_M), static=True)
    slot_colours = follower_colours.copy()
    slot_colours[:, 3] = 110  # translucent: where the robot should be, not where it is
    rec.log(
        SLOTS,
        rr.Points2D.from_fields(radii=SLOT_RADIUS_M, colors=slot_colours, labels=labels[:-1], show_labels=False),
        static=True,
    )
    rec.log(DEVIATION, rr.LineStrips2D.from_fields(colors=slot_colours, radii=0.002), static=True)
    rec.log(LINKS, rr.LineStrips2D.from_fields(radii=LINK_RADIUS_M), static=True)

    # The desired formation (offsets f_i relative to the leader) and the graph, for reference.
    rec.log(
        "setup/formation_offsets",
        rr.Points2D(np.vstack([offsets, [[0.0, 0.0]]]), labels=labels, colors=colours, radii=ROBOT_RADIUS_M),
        static=True,
    )
    rec.log("setup/graph", rr.GraphNodes(node_ids=labels, labels=labels, colors=colours), static=True)
    rec.log("setup/graph", rr.GraphEdges([(str(s), str(r)) for s, r in edges], graph_type="directed"), static=True)
    rec.log("setup/scenario", rr.TextDocument(scenario.to_toml(), media_type="text/plain"), static=True)

    names = series_names(scenario)
    for entity, n in names.items():
        rec.log(entity, rr.SeriesLines(names=n), static=True)
    return set(names)


def blueprint(edges: Sequence[tuple[int, int]]) -> rrb.Blueprint:
    """Default layout: 2D scene (+ events, graph, scenario) beside a stack of time-series views,
    opened on ``sim_time`` with the cursor following the newest data (the end of a finished run)."""
    # The trails log one segment per frame; showing (-inf, cursor] draws the whole history.
    history = rrb.VisibleTimeRanges(
        timeline=SIM_TIME,
        start=rrb.TimeRangeBoundary.infinite(),
        end=rrb.TimeRangeBoundary.cursor_relative(),
    )
    scene = rrb.Spatial2DView(
        name=TEAM_VIEW_NAME,
        origin="/",
        contents="/world/**",
        overrides={f"/{TRAILS}": history, f"/{LEADER_PATH}": history},
    )
    latency = [f"/{link_entity(s, r, 'latency_ms')}" for s, r in edges]
    loss = [f"/{link_entity(s, r, 'loss')}" for s, r in edges]
    # Legends in the top-right corner: the transients the eye looks for are at the left.
    legend = rrb.PlotLegend(corner=rrb.Corner2D.RightTop)

    def ts(name: str, origin: str, contents: Any = "$origin/**") -> rrb.TimeSeriesView:
        return rrb.TimeSeriesView(name=name, origin=origin, contents=contents, plot_legend=legend)

    series = rrb.Vertical(
        ts("Formation errors e_i (m)", "/errors", ["$origin/**", f"- /{E_TOTAL}"]),
        ts("E(t) (m)", f"/{E_TOTAL}", "$origin"),
        ts("Wheel torques (N m)", "/torques"),
        # control internals and the network's health share one slot: only one is looked at at a time
        rrb.Tabs(
            ts("Adaptive gains rho", "/control/rho"),
            ts("Sliding variables S", "/control/S"),
            ts("Commanded u (m/s^2)", "/control/u"),
            ts("Link latency (ms)", "/network", latency or "$origin/**"),
            ts("Link loss (fraction)", "/network", loss or "$origin/**"),
            ts("Plant timing", "/plant"),
            ts("Input ages (s)", "/input_ages"),
        ),
        row_shares=[1, 1, 1, 1],
    )
    side = rrb.Vertical(
        scene,
        rrb.Tabs(
            rrb.TextLogView(name="Events", origin=f"/{EVENTS}"),
            rrb.GraphView(name="Communication graph", origin="/setup/graph"),
            rrb.TextDocumentView(name="Scenario", origin="/setup/scenario"),
        ),
        row_shares=[3, 1],
    )
    # Without a timeline here the viewer picks one itself, and for a wall-clock run it picked
    # wall_time (a clock reading, where the trails' visible range does not apply).
    time_panel = rrb.TimePanel(state="collapsed", timeline=SIM_TIME, play_state="following")
    return rrb.Blueprint(rrb.Horizontal(side, series, column_shares=[3, 2]), time_panel, collapse_panels=True)
