# PID gains for the LLE (4 joints), ROS 2 parameters file (`--params-file`).
#
# Source: Amiri & Ramli 2022 (paper 001), Table 8, "Parameters of optimal filtered PID"
# tuned by ABBO, filtered form C(s) = Kp + Ki/s + Kd s/(s+N) (eq. 12, read literally):
#            Kp       Ki       Kd       N
#   hip      0.633    3.8251   6.9418   38.6768
#   knee     0.3141   1.3625   2.7641   68.1906
# The same gains serve both legs.
#
# Stored in the project's MATLAB form [kp, ki, kd, b, c, n] (architecture.md), converted
# exactly as exo_sim.pid.PIDGains.from_filtered(Kp, Ki, Kd, N) does: b = c = 1, kd = Kd / N.
#   hip  kd = 6.9418 / 38.6768  = 0.17948227361105365
#   knee kd = 2.7641 / 68.1906  = 0.040534912436611496
# Output limits: the motor supply, |U| <= 12 V (MODELS.md section 1).
/**:
  ros__parameters:
    u_min: -12.0
    u_max: 12.0
    anti_windup: clamping
    gains:
      left_hip:   {kp: 0.633,  ki: 3.8251, kd: 0.17948227361105365,  b: 1.0, c: 1.0, n: 38.6768}
      left_knee:  {kp: 0.3141, ki: 1.3625, kd: 0.040534912436611496, b: 1.0, c: 1.0, n: 68.1906}
      right_hip:  {kp: 0.633,  ki: 3.8251, kd: 0.17948227361105365,  b: 1.0, c: 1.0, n: 38.6768}
      right_knee: {kp: 0.3141, ki: 1.3625, kd: 0.040534912436611496, b: 1.0, c: 1.0, n: 68.1906}
