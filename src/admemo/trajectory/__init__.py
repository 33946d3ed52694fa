"""Trajectory math: frames, kinematics, the unicycle action space and trajectory tokens."""

from admemo.trajectory.action_space import HistoryTokenizer, UnicycleActionSpace, UniformBins
from admemo.trajectory.frames import (ego_to_world, heading_vectors, speeds_from_waypoints, step_displacements, world_to_ego,
                                      wrap_angle, yaw_from_positions)
from admemo.trajectory.views import future_xy, history_xy

__all__ = ["HistoryTokenizer", "UnicycleActionSpace", "UniformBins", "ego_to_world", "speeds_from_waypoints",
           "step_displacements", "heading_vectors", "world_to_ego", "wrap_angle", "yaw_from_positions", "future_xy", "history_xy"]
