# 2-DOF PID gains for RAX-1 (joints j1, j2), ROS 2 parameters file (`--params-file`).
#
# Source: Joyo et al. 2019 (paper 000), Tables 6 and 7, ABC-PID with the IAE objective (the
# paper's best response), MATLAB 2-DOF form eq. 11, N fixed by Table 5 (100 for j1, 200 for j2).
# These are already the project's [kp, ki, kd, b, c, n] layout (architecture.md); no conversion.
# They were tuned on the linearised model (eq. 9), hence the |u| <= 10 default saturation
# (MODELS.md section 2).
/**:
  ros__parameters:
    u_min: -10.0
    u_max: 10.0
    anti_windup: clamping
    gains:
      j1: {kp: 10.0,  ki: 9.9485, kd: 5.8094, b: 0.9521, c: 0.9198, n: 100.0}
      j2: {kp: 7.229, ki: 10.0,   kd: 0.5594, b: 0.9999, c: 0.7415, n: 200.0}
