"""The decision layer's topic names: what the paper's robot (and the stand-in) publishes, and
what ingest reads by default. Spelled here once; a robot with other names passes its own to
ingest (``IngestOptions``)."""

from __future__ import annotations

__all__ = [
    "ACTION",
    "BUMPER",
    "EXPERT",
    "INFERENCE_NS",
    "INFERENCE_OPS",
    "ODOM",
    "REWARD",
    "STATE",
    "TF",
]

ODOM = "/odom"  #: nav_msgs/Odometry of the base
TF = "/tf"  #: tf2_msgs/TFMessage (map->odom from SLAM, odom->base from the base)
ACTION = "/decision/action"  #: std_msgs/Int32, the chosen direction 0-7 at each action's start
BUMPER = "/mobile_base/events/bumper"  #: kobuki_msgs/BumperEvent
STATE = "/decision/state"  #: std_msgs/Int32, the robot's own state label at each action's end
REWARD = "/decision/reward"  #: std_msgs/Float64, the reward of each trial action
EXPERT = "/decision/expert"  #: std_msgs/String, the expert that chose each trial action
INFERENCE_NS = "/decision/inference_ns"  #: std_msgs/Int64, the winner's inference time
#: std_msgs/Int64, the winner's inference in counted Bellman backups (the ``ops`` cost)
INFERENCE_OPS = "/decision/inference_ops"
