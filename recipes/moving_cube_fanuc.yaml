# Thesis experiment 2 (§6.2) — the moving cube — with the robot behind the Fanuc DPM
# protocol: `robot: fanuc_dpm` talks TCP to a controller running the dpc KAREL server.
# Here the controller is the loopback emulator (`emulator:`), started in-process on
# 127.0.0.1 around the simulated M-20iA of the simulated cell, so the simulated tracker
# sees the robot the emulator drives. Everything runs in real time (`clock: real`):
# 8 ms ITPs, the $INI_OFS mailbox, stationary tracking with DO[1] and the sync signal.
#
#   dpc run recipes/moving_cube_fanuc.yaml
#   dpc run recipes/moving_cube_fanuc.yaml --set steps.2.teach_approach.holes=[H1] --set steps.3.insert.holes=[H1]
#   dpc run recipes/moving_cube_fanuc.yaml --set devices.robot.config.emulator.dynamics=ideal \
#       --set devices.tracker.config.dynamics=ideal --set estimator.response=ideal   # the ideal cell
#
# The cell is `nominal` (the arm lags and rings, the tracker is late and its noise
# coloured; see plugins/dpc_sim/README.md). The $INI_OFS hand-over is the first 2 ITPs
# of the arm's dead time. After each jog or move the teach steps wait until the tracker
# sees the tool still (`still:` of teach_uframe / teach_tcp / teach_approach).
#
# Against a real controller (or `dpc emulate fanuc-dpm --port 59002` in another shell),
# drop `emulator:` and give `host`/`port`; the tracker must then be a real one too.
schema_version: 1
name: moving_cube_fanuc
description: Experiment 2 of the thesis through the Fanuc DPM protocol, against the loopback emulator.
seed: 1
clock: real

devices:
  tracker:
    plugin: sim
    config:
      part_motion:
        step_between_holes_mm: 3.0
        step_between_holes_deg: 0.4
        drift_mm_s: [0.01, -0.01, 0.0]
      dynamics: nominal           # 50 ms pipeline latency, AR(1) noise; it sees the emulated arm ring
  robot:
    plugin: fanuc_dpm
    config:
      max_offset_mm: 8.6          # thesis eq. 6.12: what DPM executes in 10 tracker frames
      max_offset_deg: 2.0
      track_backoff_mm: 1.0       # the tracking routine's approach move (a zero-distance one raises DPMO-005)
      reply_timeout_s: 0.3        # the emulator shares this process: a loaded VM stalls it ~100 ms at a time
                                  # (measured: one GET_STATUS unanswered for 150 ms in 12 runs at load 5–6);
                                  # against a real controller 0.15 s
      max_tracker_age_s: 0.3      # the nominal tracker's frames are 50 ms old when they arrive, and the emulator
                                  # shares this process (and its GIL) with the job: allow for scheduling gaps
                                  # on a loaded machine; against a real controller 0.2 s
      emulator:
        dynamics: nominal       # the emulated arm: 16 ms dead time, 33 ms servo lag, 10 Hz mode, 0.02 mm backlash
        max_offset_mm: 10.0       # the controller-side limits (the KAREL server's)
        max_offset_deg: 2.5
        robot:
          jog_s: 0.3              # an operator quicker than the default 5 s (real time!): the arm
          settle_s: 0.1           # still rings when the jog ends; the teach steps wait until it is still

controller:
  plugin: predictive    # delay-aware deadbeat on the estimator's settled error

models: {tool: tool, part: cube}
part: parts/thesis_cube.yaml

estimator:
  kind: kalman        # every frame, also while the arm moves; the cell's response model:
  response: nominal   # a preset or the file `dpc identify` writes
filter:               # (the window estimator's: --set estimator.kind=window)
  kind: mean
  window: 4
  fine_window: 16
  part_window: 30
wait:
  strategy: until_consumed
  settle_frames: 0
tolerance:
  position_mm: 0.05
  orientation_deg: 0.05
  goal_position_mm: 0.01      # trim inside the band before inserting
  goal_orientation_deg: 0.01
safety:
  max_step_mm: 10
  max_step_deg: 2
  max_total_mm: 10
  max_total_deg: 2
  tracking_timeout_s: 1.0
  hole_timeout_s: 30

steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 20}
  - teach_tcp:
      point: [150, 150, 250]
      orientations: [[180, 0, 0], [160, 0, 0], [180, 20, 0], [200, -10, 45], [170, -20, -45]]
  - teach_approach: {holes: all, standoff_mm: 5, samples: 30}
  - insert: {holes: all, depth_mm: 20, control: pose}
