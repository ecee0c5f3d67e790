# exo-launch graph: the lower-limb exoskeleton (both legs) following the gait of paper 001
# (eqs. 41-44, stride period 2 s) in lockstep with the ABBO gains of Table 8.
#
#   exo-launch lle_gait --duration 10
#   exo-launch lle_gait --set global.mode=realtime --set global.rate_hz=500
description: LLE gait training, plant + 4 PID nodes + trajectory, lockstep at 1 kHz

# Applied to every node (`-p name:=value`); a node's own parameters override them.
global:
  robot: lle
  rate_hz: 1000.0
  mode: lockstep

# Passed to every node as `--params-file` (relative to this file's directory).
params_file: lle_abbo_gains.yaml

nodes:
  plant_sim:
    executable: plant_sim
  pid_left_hip:
    executable: pid_controller
    parameters: {joint: left_hip}
  pid_left_knee:
    executable: pid_controller
    parameters: {joint: left_knee}
  pid_right_hip:
    executable: pid_controller
    parameters: {joint: right_hip}
  pid_right_knee:
    executable: pid_controller
    parameters: {joint: right_knee}
  trajectory:
    executable: trajectory
    parameters:
      mode: gait                     # the trajectory's mode is its reference kind
      gait_freq: 3.141592653589793   # f in rad/s (eqs. 41-44): 2 s stride

# Started only with `exo-launch --record`.
recorder:
  required: false
  # no sigint_timeout: the launcher gives the recorder its stated stop bound plus a margin
  # (exo_ros/bag/stopping.py LAUNCHER_SIGINT_S, from the measured stop times)
  parameters:
    output_dir: bags
    time_source: sim   # lockstep: log time = sim time (use auto or wall in real time)
