"""Controllers of SPEC section 3 as pure step functions: position control and path following."""

from services.robot_agent.control.path_following import PathCommand, PathTrack, path_step
from services.robot_agent.control.position import ControlOutput, position_step

__all__ = ["ControlOutput", "PathCommand", "PathTrack", "path_step", "position_step"]
