"""The 2D scene of a recording: robots, headings, trails, the desired formation and the graph's links,
decimated to ``scene_hz`` frames per simulated second.

A frame is taken from the first ground-truth sample in each ``1/scene_hz`` slot of sim_time, the
same rule whether rows arrive one at a time or as a whole run, so both paths draw the same frames.
Trails are O(n): each frame logs only the newest segment, and the default blueprint gives the trail
entities a visible time range from -inf to the time cursor, so the viewer draws the history."""

from __future__ import annotations

import numpy as np
import rerun as rr

from formation.scenario import Scenario
from formation.tools.recording import layout as L
from formation.tools.recording.sending import Sender


class SceneFrames:
    """Picks the scene frames out of ground-truth rows and sends them (keeps the decimation and
    trail state between calls)."""

    def __init__(self, scenario: Scenario, scene_hz: float) -> None:
        if scene_hz <= 0:
            raise ValueError(f"scene_hz must be > 0, got {scene_hz}")
        self.scene_hz = float(scene_hz)
        robot_ids = scenario.robot_ids
        row = {r: i for i, r in enumerate(robot_ids)}
        edges = scenario.graph.edges()
        self.n_followers = len(scenario.followers)
        self.n_edges = len(edges)
        self._offsets = np.array([f.offset_m for f in scenario.followers], dtype=float).reshape(-1, 2)
        self._edge_rows = np.array([(row[s], row[r]) for s, r in edges], dtype=int).reshape(-1, 2)
        self._last_slot = -1
        self._last_xy: np.ndarray | None = None

    def write(
        self,
        send: Sender,
        t_s: np.ndarray,
        wall: np.ndarray | None,
        states: np.ndarray,
        link_colours: np.ndarray,
        draw_links: bool,
    ) -> None:
        """Ground-truth rows: ``t_s`` (n,) s, ``states`` (n, robots, 5), ``link_colours`` (n, edges, 4)
        RGBA per row; sends the rows that start a new scene slot."""
        # 1e-9 guards t = k/hz landing just below the slot boundary
        slots = np.floor(t_s * self.scene_hz + 1e-9).astype(np.int64)
        before = np.maximum.accumulate(np.concatenate([[self._last_slot], slots]))[:-1]
        keep = np.nonzero(slots > before)[0]
        if keep.size == 0:
            return
        self._last_slot = int(max(self._last_slot, slots.max()))
        wall = None if wall is None else wall[keep]
        self._frames(send, t_s[keep], wall, states[keep], np.asarray(link_colours)[keep], draw_links)

    def _frames(
        self,
        send: Sender,
        t_s: np.ndarray,
        wall: np.ndarray | None,
        states: np.ndarray,
        colours: np.ndarray,
        links: bool,
    ) -> None:
        n_r = states.shape[1]
        n_f = self.n_followers
        xy = states[:, :, :2]
        theta = states[:, :, 2]
        send.partitioned(L.ROBOTS, t_s, wall, n_r, rr.Points2D.columns(positions=xy.reshape(-1, 2)))
        vectors = L.HEADING_ARROW_M * np.stack([np.cos(theta), np.sin(theta)], axis=-1)
        arrows = rr.Arrows2D.columns(origins=xy.reshape(-1, 2), vectors=vectors.reshape(-1, 2))
        send.partitioned(L.HEADINGS, t_s, wall, n_r, arrows)

        # Newest segment of every trail: from the previous frame's position to this one.
        first = self._last_xy if self._last_xy is not None else xy[0]
        prev = np.concatenate([first[None], xy[:-1]], axis=0)
        self._last_xy = xy[-1].copy()
        segments = np.stack([prev, xy], axis=2)  # (frames, robots, 2 points, 2)
        # strips as one (k, 2, 2) array, not a list of k arrays: the same Arrow column, and rerun
        # converts a list strip by strip (3 ms per frame of a 100-robot team, most of the monitor's time)
        trails = rr.LineStrips2D.columns(strips=segments[:, :n_f].reshape(-1, 2, 2))
        send.partitioned(L.TRAILS, t_s, wall, n_f, trails)
        leader = rr.LineStrips2D.columns(strips=segments[:, n_f].reshape(-1, 2, 2))
        send.partitioned(L.LEADER_PATH, t_s, wall, 1, leader)

        # Desired formation drawn around the leader's current position (offsets are world-frame, eq. 16).
        slots = xy[:, n_f][:, None, :] + self._offsets[None]
        send.partitioned(L.SLOTS, t_s, wall, n_f, rr.Points2D.columns(positions=slots.reshape(-1, 2)))
        deviation = np.stack([xy[:, :n_f], slots], axis=2)
        strips = rr.LineStrips2D.columns(strips=deviation.reshape(-1, 2, 2))
        send.partitioned(L.DEVIATION, t_s, wall, n_f, strips)

        if links and self.n_edges:
            ends = np.stack([xy[:, self._edge_rows[:, 0]], xy[:, self._edge_rows[:, 1]]], axis=2)
            cols = rr.LineStrips2D.columns(strips=ends.reshape(-1, 2, 2), colors=colours.reshape(-1, 4))
            send.partitioned(L.LINKS, t_s, wall, self.n_edges, cols)
