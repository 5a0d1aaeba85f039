# The arm's geometry (DESIGN.md section 2), in ROS 2 parameter-file format so that
# `--ros-args --params-file config/arm.yaml` works for any node; the ROS-free library
# (octo_ros.kinematics.ArmModel.from_yaml) reads the same file.
/**:
  ros__parameters:
    arm:
      preset: paper        # paper (equal volumes, h_i ~ alpha^-2(i-1)) | equal_length (h_i = L0/N)
      segments: 20         # N, number of Gough-Stewart segments, 1..2000
      alpha: 0.0           # r_b / r_a of every segment (Eq. 5), [0, 1]; 0: follow the arm, 0.95 for N <= 20 and
                           # 0.95^(19/(N-1)) beyond (the 20-segment arm's total taper); a value in (0, 1] holds for every N
      base_radius: 0.25    # r_0, base radius of segment 1 at home, m, > 0
      length: 5.0          # L0, initial length of the straight arm, m, > 0
