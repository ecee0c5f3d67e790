# exo-launch graph: RAX-1 shoulder exoskeleton, internal/external rotation exercise (paper 000 section 5.3,
# ROM -50..90 deg), 0..90 deg sine at 0.25 Hz, in lockstep with the ABC-PID (IAE) gains.
# The exercise drives joint j1; both joints are controlled (the other one holds its position).
#
# Runs on the linearised model the gains were tuned on (robot: rax1_linear, |u| <= 10); for the
# nonlinear 24 V model use `--set global.robot=rax1` with gains tuned for it.
#
#   exo-launch rax1_rotation --duration 8
#   exo-launch rax1_rotation --set nodes.trajectory.parameters.form=ramp
description: RAX-1 internal/external rotation, plant + 2 PID nodes + trajectory, lockstep at 1 kHz

global:
  robot: rax1_linear
  rate_hz: 1000.0
  mode: lockstep

params_file: rax1_abc_gains.yaml

nodes:
  plant_sim:
    executable: plant_sim
  pid_j1:
    executable: pid_controller
    parameters: {joint: j1}
  pid_j2:
    executable: pid_controller
    parameters: {joint: j2}
  trajectory:
    executable: trajectory
    parameters:
      mode: exercise   # the trajectory's mode is its reference kind
      exercise: rotation
      form: sine
      range_deg: [0.0, 90.0]
      freq_hz: 0.25

recorder:
  required: false
  # no sigint_timeout: the launcher gives the recorder its stated stop bound plus a margin
  # (exo_ros/bag/stopping.py LAUNCHER_SIGINT_S, from the measured stop times)
  parameters:
    output_dir: bags
    time_source: sim   # lockstep: log time = sim time (use auto or wall in real time)
