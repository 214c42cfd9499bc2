# How far one joint may be from its set-point (ROS 2 Jazzy control_msgs/JointTolerance, from its docs).
# 0 = not given (the server's default applies); -1 = no limit for this joint.
string name
float64 position      # rad (revolute) or m (prismatic)
float64 velocity      # rad/s or m/s
float64 acceleration  # rad/s^2 or m/s^2
