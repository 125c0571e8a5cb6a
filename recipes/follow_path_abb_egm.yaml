# follow_path (issue 16) with the robot behind ABB's Externally Guided Motion, pose mode:
# `robot: abb_egm` streams, every 4 ms EGM cycle, the path's pose on the recipe's
# schedule plus the correction (EgmSensor); the RAPID module runs EGMActPose with the
# path's \MaxSpeedDeviation / \MaxPosDeviation and EGMRunPose. (EGM's path-correction
# mode carries offsets across the path only, every 48 ms: see plugins/dpc_abb_egm/README.md.)
# The line along the cube's top edge and the circle round hole H1 of
# recipes/follow_path.yaml, at 20 mm/s. The controller is the loopback emulator
# (`emulator:`): EGM's low-pass filter, ramp-in and speed limit in front of the simulated
# M-20iA of the cell (its kinematic errors and nominal dynamics). Real time.
#
#   dpc run recipes/follow_path_abb_egm.yaml
#
# Against a real controller drop `emulator:` and give command_host/command_port,
# egm_host/egm_port and robot_address (and a real tracker). Untested on a controller.
schema_version: 1
name: follow_path_abb_egm
description: A line and a circle corrected while moving, through ABB EGM, against the loopback emulator.
seed: 1
clock: real

devices:
  tracker:
    plugin: sim
    config:
      dynamics: nominal           # 29 Hz, 50 ms pipeline latency, AR(1) noise
  robot:
    plugin: abb_egm
    config:
      max_offset_mm: 8.6
      max_offset_deg: 2.0
      max_mm_per_cycle: 1.0       # a guard (250 mm/s) for plain tracking
      max_deg_per_cycle: 0.25
      path_mm_per_cycle: 0.1      # along a path the correction grows at 25 mm/s (DPM's rate)
      path_deg_per_cycle: 0.025
      path_lead_s: 0.012          # fed forward: one EGM cycle (4 ms) + the \LpFilter 20 Hz lag 1/(2π·20) s
      path_max_total_mm: 10
      path_max_total_deg: 2.5
      max_silence_s: 0.25         # the emulator shares this process (and its GIL) with the job
      max_tracker_age_s: 0.4      # the path's first correction comes from frames taken at rest before
                                  # the path's start (its commands take a while on a loaded machine)
      emulator:                   # EGMActPose's numbers in controller/DPC_EGM.mod
        dynamics: nominal         # 16 ms dead time, 33 ms servo lag, 10 Hz mode, 0.02 mm backlash
        lp_filter_hz: 20          # \LpFilter
        ramp_in_s: 0.05           # \RampInTime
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
