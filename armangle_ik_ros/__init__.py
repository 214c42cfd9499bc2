"""armangle_ik_ros: closed-form arm-angle IK, an rclpy node and an MRJ-style CAN bridge.

Flow: pose -> kinematics (solver) -> joint targets -> can_bridge -> CAN -> mrj_sim / real arm
-> feedback -> node -> JointState.
"""
__version__ = "0.1.0"
