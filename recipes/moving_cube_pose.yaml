# Thesis experiment 2 (§6.2): dynamic pose correction to insert the holes of a
# moving cube. The approach pose of each hole is taught relative to the tracked
# cube (eq. 6.2); the desired pose follows the cube (eq. 6.3–6.4), which steps
# between holes and drifts slowly. Position and orientation are corrected in the
# user frame until within ±0.05 mm / ±0.05°, then the pin is inserted.
#
#   dpc run recipes/moving_cube_pose.yaml --seed 3
#   dpc run recipes/moving_cube_pose.yaml --set controller.plugin=pid   # the thesis's PID
#   dpc run recipes/moving_cube_pose.yaml --set devices.robot.config.dynamics=ideal \
#       --set devices.tracker.config.dynamics=ideal --set estimator.response=ideal   # the ideal cell
schema_version: 1
name: moving_cube_pose
description: Experiment 2 of the thesis in the simulated cell, with dpc's best controller.
seed: 1
clock: simulated

devices:
  tracker:
    plugin: sim
    config:
      part_motion:
        step_between_holes_mm: 3.0     # the operator nudges the cube between holes
        step_between_holes_deg: 0.4
        drift_mm_s: [0.002, -0.002, 0.0]  # and it creeps (10 mm/h)
      dynamics: nominal                 # 50 ms pipeline latency, AR(1) noise (ideal: --set)
  robot:
    plugin: sim
    config:
      dynamics: nominal   # 16 ms dead time, 33 ms servo lag, 10 Hz mode, 0.02 mm backlash

controller:
  plugin: predictive    # delay-aware deadbeat on the estimator's settled error

models: {tool: tool, part: cube}
part: parts/thesis_cube.yaml

estimator:
  kind: kalman        # every frame, also while the arm moves; the cell's response model:
  response: nominal   # a preset or the file `dpc identify` writes
filter:               # (the window estimator's: --set estimator.kind=window)
  kind: mean
  window: 4          # short window while far from the target
  fine_window: 16    # near the target decide on a long window: the tracker noise averages down
  part_window: 60    # the cube is still most of the time; restarts when it jumps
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
  - teach_tcp:              # the three-point method generalised to five orientations
      point: [150, 150, 250]
      orientations: [[180, 0, 0], [170, 0, 0], [180, 10, 0], [190, -5, 30], [175, -10, -30]]
      max_rms_mm: 4.0        # the flange poses come from the uncalibrated nominal kinematics
  # 180 frames (6.2 s): the taught pose's noise is a floor of every hole's final error;
  # a still window of 180 valid frames takes longer when the tracker loses frames
  - teach_approach: {holes: all, standoff_mm: 5, samples: 180, still: {timeout_s: 20}}
  - insert: {holes: all, depth_mm: 20, control: pose}
