"""Every Zenoh key expression of the product, built from the fleet name, in one place.

Layout (FLEET defaults to "swarm"):
    FLEET/robot/ID/{telemetry,cmd,pose,trace,status,detection,path,track}  robot and agent data
    FLEET/robot/ID/{task,ack}                                             from the coordinator to one robot
    FLEET/map/update, FLEET/map/snapshot (queryable)                      the fused map
    FLEET/mission/state (pub and queryable), FLEET/event                  the mission and its log
    FLEET/sim/truth, FLEET/sim/world (queryable)                          ground truth: viewer and score only
    FLEET/alive/{robot/ID,coordinator,sim,viewer}                         liveliness tokens
"""

from __future__ import annotations

from dataclasses import dataclass

DEFAULT_FLEET = "swarm"
ROBOT_TOPICS = ("telemetry", "cmd", "pose", "trace", "status", "detection", "path", "track", "task", "ack")


def _check_chunk(name: str, what: str) -> str:
    if not name or any(c in name for c in "/*$?#") or name.strip() != name:
        raise ValueError(f"invalid {what} {name!r}: expected a non-empty name without '/', '*', '$', '?', '#'")
    return name


@dataclass(frozen=True)
class Keys:
    """Key expressions of one fleet."""

    fleet: str = DEFAULT_FLEET

    def __post_init__(self) -> None:
        for part in self.fleet.split("/"):
            _check_chunk(part, "fleet name")

    def robot(self, robot_id: str, topic: str) -> str:
        if topic not in ROBOT_TOPICS:
            raise ValueError(f"unknown robot topic {topic!r}; known: {', '.join(ROBOT_TOPICS)}")
        return f"{self.fleet}/robot/{_check_chunk(robot_id, 'robot id')}/{topic}"

    def all_robots(self, topic: str) -> str:
        if topic not in ROBOT_TOPICS:
            raise ValueError(f"unknown robot topic {topic!r}; known: {', '.join(ROBOT_TOPICS)}")
        return f"{self.fleet}/robot/*/{topic}"

    @staticmethod
    def robot_of(key: str) -> str:
        """The robot id in a FLEET/robot/ID/... or FLEET/alive/robot/ID key."""
        parts = key.split("/")
        i = len(parts) - 1 - parts[::-1].index("robot")
        return parts[i + 1]

    @property
    def map_update(self) -> str:
        return f"{self.fleet}/map/update"

    @property
    def map_snapshot(self) -> str:
        return f"{self.fleet}/map/snapshot"

    @property
    def mission_state(self) -> str:
        return f"{self.fleet}/mission/state"

    @property
    def event(self) -> str:
        return f"{self.fleet}/event"

    @property
    def sim_truth(self) -> str:
        return f"{self.fleet}/sim/truth"

    @property
    def sim_world(self) -> str:
        return f"{self.fleet}/sim/world"

    def alive_robot(self, robot_id: str) -> str:
        return f"{self.fleet}/alive/robot/{_check_chunk(robot_id, 'robot id')}"

    @property
    def alive_robots(self) -> str:
        return f"{self.fleet}/alive/robot/*"

    def alive(self, role: str) -> str:
        return f"{self.fleet}/alive/{_check_chunk(role, 'role')}"

    @property
    def alive_all(self) -> str:
        return f"{self.fleet}/alive/**"
