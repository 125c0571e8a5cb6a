# follow_path (issue 16) with the robot behind KUKA's RobotSensorInterface: the KRL
# program runs the path's LIN/CIRC motions itself with RSI on (RSI_ON #RELATIVE), and
# `robot: kuka_rsi` answers every 4 ms IPO cycle with the next piece of the correction
# (RKorr, relative, in BASE), superposed on the interpolated path. The line along the
# cube's top edge and the circle round hole H1 of recipes/follow_path.yaml, at 20 mm/s.
# The controller is the loopback emulator (`emulator:`): the simulated M-20iA of the
# cell runs the path (the sim robot's interpolation, its kinematic errors and nominal
# dynamics) while RSI's rules apply (POSCORR limits, the late-packet counter). Real time.
#
#   dpc run recipes/follow_path_kuka_rsi.yaml
#
# Against a real controller drop `emulator:` and give command_host/command_port,
# rsi_host/rsi_port and robot_address (and a real tracker). Untested on a controller:
# see plugins/dpc_kuka_rsi/README.md.
schema_version: 1
name: follow_path_kuka_rsi
description: A line and a circle corrected while moving, through KUKA RSI, against the loopback emulator.
seed: 1
clock: real

devices:
  tracker:
    plugin: sim
    config:
      dynamics: nominal           # 29 Hz, 50 ms pipeline latency, AR(1) noise
  robot:
    plugin: kuka_rsi
    config:
      max_offset_mm: 8.6
      max_offset_deg: 2.0
      max_mm_per_cycle: 0.1       # RKorr pieces: 0.1 mm per 4 ms = 25 mm/s (DPM's rate)
      max_deg_per_cycle: 0.025
      correction_frame: BASE      # POSCORR RefCorrSys
      path_max_total_mm: 10       # within POSCORR's ±10 mm
      path_max_total_deg: 2.5
      max_silence_s: 0.25         # the emulator shares this process (and its GIL) with the job
      max_tracker_age_s: 0.4      # the path's first correction comes from frames taken at rest before
                                  # the path's start (its commands take a while on a loaded machine)
      emulator:
        dynamics: nominal         # 16 ms dead time, 33 ms servo lag, 10 Hz mode, 0.02 mm backlash
        timeout_packets: 100
        lim_mm: 10.0
        max_rot_deg: 2.5
        robot:
          jog_s: 0.3
          settle_s: 0.1

models: {tool: tool, part: cube}
part: parts/thesis_cube.yaml

estimator:
  response: nominal               # the arm's response model the path predictor uses
safety:
  max_step_mm: 10
  max_step_deg: 2
  max_total_mm: 10
  max_total_deg: 2
  tracking_timeout_s: 0.5

steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 20}
  - teach_tcp:
      point: [150, 150, 250]
      orientations: [[180, 0, 0], [170, 0, 0], [180, 10, 0], [190, -5, 30], [175, -10, -30]]
      max_rms_mm: 4.0
  - follow_path:
      id: top_edge
      segments:
        - line: {start: [-50, 50.8, 50.8], end: [50, 50.8, 50.8]}   # along the top edge
      speed_mm_s: 20
      standoff_mm: 5
      tool_z: [0, 0, -1]
      lead_in_mm: 10
      tolerance_mm: 0.1
  - follow_path:
      id: circle_H1
      segments:
        - arc: {hole: H1, radius_mm: 40, sweep_deg: 360}
      speed_mm_s: 20
      standoff_mm: 5
      lead_in_mm: 10
      tolerance_mm: 0.1
