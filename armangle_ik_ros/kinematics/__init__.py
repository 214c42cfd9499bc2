"""Pure-numpy kinematics of the SRS arm (no rclpy, no can): usable from a notebook."""
from .arm import ArmModel, preset_names
from .fk import forward_kinematics, pose_error
