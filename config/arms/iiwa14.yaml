# Section 7.2 arm (KUKA LBR iiwa 14 geometry): link lengths of Sec. 7.2, joint limits of Table 6.
name: iiwa14
links_m: {d_bs: 0.36, d_se: 0.42, d_ew: 0.40, d_wt: 0.126}
joint_names: [iiwa_joint_1, iiwa_joint_2, iiwa_joint_3, iiwa_joint_4, iiwa_joint_5, iiwa_joint_6, iiwa_joint_7]
lower_deg: [-170, -120, -170, -120, -170, -120, -175]
upper_deg: [170, 120, 170, 120, 170, 120, 175]
# KUKA's published iiwa 14 R820 axis speeds.
velocity_limit_deg_s: [85, 85, 100, 75, 130, 135, 135]
