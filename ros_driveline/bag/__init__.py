"""rosbag2 MCAP bags of the driveline node's topics (issue 5), written and read with
rosbags; batch making, lock-step regression replay, live replay through the node.

No rclpy here except in :mod:`ros_driveline.bag.live` (record, live replay).
See docs/bags.md.
"""
from .check import CheckResult, check_bag, check_report, replay_recording
from .compare import LIVE, STRICT, Comparison, Tol, compare
from .errors import (BagCorruptError, BagError, BagExistsError, BagMetadataError, BagNotFoundError,
                     BagTopicMissingError, BagTypeError)
from .io import BagWriter, Channel, Recording, read_bag, zoh_inputs
from .make import make_bag
from .simrun import REFERENCE, Manoeuvre, lockstep, params_sha256, replay_setup

__all__ = [
    "BagCorruptError", "BagError", "BagExistsError", "BagMetadataError", "BagNotFoundError",
    "BagTopicMissingError", "BagTypeError", "BagWriter", "Channel", "CheckResult", "Comparison", "LIVE",
    "Manoeuvre", "REFERENCE", "Recording", "STRICT", "Tol", "check_bag", "check_report", "compare",
    "lockstep", "make_bag", "params_sha256", "read_bag", "replay_recording", "replay_setup", "zoh_inputs",
]
