"""What the detector swept while nobody was listening: point h's segments, kept while the coordinator is out of
reach (nothing heard from it for 3 s, or its liveliness token gone) and handed over when it is heard again
(services/robot_agent/service.py sends them as a SweptTrack). Pure: no I/O, the wall clock passed in.

The poses of a partition are published all the same and lost; without this, the coordinator would count that
ground as never swept and send a robot to sweep it again. The silence is noticed only after a while, so the
last `recent_s` seconds are always kept: they are the start of a track when it is.
"""

from __future__ import annotations

import math
from collections import deque

from shared.kinematics import point_h
from shared.messages import Pose

MAX_SEGMENTS = 200_000  # the message's limit: 5.5 h at 10 Hz; beyond it the oldest go (and are swept again)


class SweptRecorder:
    def __init__(self, detector_offset_m: float, *, recent_s: float = 5.0, max_gap_m: float = 0.2):
        self.a = detector_offset_m
        self.recent_s = recent_s
        self.max_gap_m = max_gap_m
        self.listening = False  # the coordinator's token is there
        self.segments: deque[tuple[float, tuple[float, float, float, float]]] = deque(maxlen=MAX_SEGMENTS)
        self._last: tuple[float, float] | None = None

    def on_pose(self, pose: Pose, now_s: float) -> None:
        """The agent's pose of this tick: a swept segment from the last sweeping one."""
        if not pose.sweeping:
            self._last = None
            return
        hx, hy = (float(v) for v in point_h(pose.x, pose.y, pose.phi, self.a))
        last, self._last = self._last, (hx, hy)
        if last is not None and math.hypot(hx - last[0], hy - last[1]) <= self.max_gap_m:
            self.segments.append((now_s, (last[0], last[1], hx, hy)))
        if self.listening:
            while self.segments and now_s - self.segments[0][0] > self.recent_s:
                self.segments.popleft()

    def set_listener(self, up: bool) -> list[tuple[float, float, float, float]]:
        """The coordinator's token came (up) or went. When it comes back: the segments kept since it went
        (with the recent ones before), to send; they are then forgotten."""
        was, self.listening = self.listening, up
        if not up or was:
            return []
        out = [seg for _, seg in self.segments]
        self.segments.clear()
        return out
