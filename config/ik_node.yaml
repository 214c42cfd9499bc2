# Parameters of the armangle_ik node (ik_node). Load with:
#   ros2 run armangle_ik_ros ik_node --ros-args --params-file config/ik_node.yaml
# Each value here equals the built-in default; test/test_node_parameters.py keeps the two in step.
# Radians and metres throughout; write doubles with a decimal point (ROS types a list by its first entry).
# Not listed because they default from the arm file (set them to override):
#   joint_names, can.v_max_rad_s, can.a_max_rad_s2, can.j_max_rad_s3 (the arm's velocity, acceleration and
#   jerk limits; an override may only be lower), simulator.initial_position_rad (0, clipped).
# A name the node does not know is an error at start. `ros2 param set` works for solver.alpha, .beta, .gamma,
# .n, .eps, .preferred_config, joint_state_rate_hz, joint_command_rate_hz, diagnostics_rate_hz, path_rate_hz,
# quaternion_tolerance, enable_timeout_s and tf_timeout_s (parameters.RUNTIME_PARAMETERS); the rest is read-only.
# `/**` matches the node under any name and namespace (a launch file may rename or namespace it).
/**:
  ros__parameters:
    arm: iiwa14                  # preset in config/arms/ (iiwa14, paper_sec7_1, humanoid_sec7_3) or a YAML path
    base_frame_id: base_link     # frame of targets and end_pose, root link of robot_description
    tool_frame_id: tool0         # URDF link of the tool point; targets are this point's pose
    base_mount:                  # the arm's own base (DH frame 0) in base_frame_id, e.g. a shoulder on a torso
      xyz_m: [0.0, 0.0, 0.0]
      rpy_rad: [0.0, 0.0, 0.0]   # roll, pitch, yaw (URDF: R = Rz(yaw) Ry(pitch) Rx(roll))
    tool:                        # tool point in the flange frame (DH frame 7), e.g. a gripper's TCP
      xyz_m: [0.0, 0.0, 0.0]
      rpy_rad: [0.0, 0.0, 0.0]
    # Static frames a target may name: the pose [x, y, z, roll, pitch, yaw] of each frame in base_frame_id.
    # frames:
    #   world: [0.0, 0.0, -0.8, 0.0, 0.0, 0.0]
    tf_timeout_s: 0.05           # other frames: TF lookup (where tf2_ros is installed), then rejected
    solver:
      alpha: 0.5                 # objective weights (eq. 46-47)
      beta: 0.5
      gamma: 1.0                 # minimum joint change towards the previous solution
      n: 8                       # Algorithm 1 subdivisions
      eps: 1.0e-9                # Algorithm 1 tolerance, rad
      preferred_config: [0, 0, 0]   # (l2, l4, l6) each +1/-1; [0, 0, 0] = best / keep the current one
      separate_process: true     # keeps the solver off this process's GIL (the CAN threads need it)
    can:
      interface: virtual         # socketcan, pcan, slcan, ... for a real controller
      channel: mrj0
      bitrate: 1000000
      rate_hz: 200.0             # command stream rate
      zero_offset_rad: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
      direction: [1, 1, 1, 1, 1, 1, 1]
      feedback_timeout_cycles: 10 # 50 ms at 200 Hz; 3 faulted under solver load (shared GIL)
      heartbeat_hz: 50.0
      watchdog_ms: 100
      stop_timeout_s: 2.0        # disable while moving: controlled stop, DISABLE at standstill or after this
      send_timeout_s: 0.05       # one CAN send; longer -> FAULT "bus error on send" (< watchdog_ms, the loop stall)
    simulator:
      enabled: true              # the simulated MRJ controller on the virtual bus; false for real hardware
    auto_enable: false           # otherwise call the `enable` service
    enable_timeout_s: 1.0
    joint_state_rate_hz: 100.0   # joint_states and end_pose, >= 50
    joint_command_rate_hz: 100.0 # samples of the set-point on the wire (which runs at can.rate_hz)
    path_rate_hz: 100.0          # for target_path messages whose stamps are all zero
    path_timing: retime          # stamps beyond the v/a limits: retime (slower, warning with the factor) or reject
    path_max_retime_factor: 10.0 # the solver's velocity windows allow stamps this many times too fast
    diagnostics_rate_hz: 1.0
    quaternion_tolerance: 1.0e-6 # non-unit quaternions beyond this are normalized with a warning
    run_duration_s: 0.0          # 0 = run until shut down
    trajectory:                  # the joint_trajectory topic and the FollowJointTrajectory action
      action_name: ~/follow_joint_trajectory
      feedback_rate_hz: 20.0     # action feedback and tolerance checks, >= 10
      path_tolerance_rad: 0.1    # defaults where a goal gives none (0) per joint; -1 in a goal = unchecked
      goal_tolerance_rad: 0.002
      stopped_velocity_tolerance_rad_s: 0.01
      goal_time_tolerance_s: 0.5
      start_tolerance_rad: 0.01  # a point at t = 0 must be this close to the measured joints
