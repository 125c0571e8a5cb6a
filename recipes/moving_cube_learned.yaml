# Thesis §6.1.1 on experiment 2: learned-pose reuse on the moving cube. Round 1
# corrects every hole from its taught approach pose (as moving_cube_pose) and
# learns, per hole, the correction that put the tool on target; round 2 (and any
# later run with the same file) starts each hole from the learned pose, so the
# correction starts almost on target. A learned start that is off by more than
# the bound (drift, tool change) is discarded and the hole corrected from scratch.
#
#   dpc run recipes/moving_cube_learned.yaml
#   dpc learned show recipes/learned/moving_cube_learned.json
#   dpc learned clear recipes/learned/moving_cube_learned.json
schema_version: 1
name: moving_cube_learned
description: Experiment 2 with learned-pose reuse over two rounds (thesis §6.1.1).
rounds: 2
seed: 1
clock: simulated

devices:
  tracker:
    plugin: sim
    config:
      part_motion:
        # the cube creeps (10 mm/h) and turns slowly; the learned corrections follow it.
        # (With the operator nudging it at every approach, as in moving_cube_pose, the
        # step happens after the start is aimed and must be corrected every round:
        # learning cannot remove that part — see benchmarks/bench_learned.py.)
        drift_mm_s: [0.002, -0.002, 0.0]
        drift_deg_s: 0.001
      dynamics: nominal
  robot:
    plugin: sim
    config: {dynamics: nominal}

controller:
  plugin: learned
  config:
    inner: {plugin: predictive}
    file: learned/moving_cube_learned.json   # relative to this recipe's folder
    max_start_error_mm: 0.5     # a learned start further off than this is discarded
    max_start_error_deg: 0.25

models: {tool: tool, part: cube}
part: parts/thesis_cube.yaml

estimator: {kind: kalman, response: nominal}
filter:
  kind: mean
  window: 4          # short window while far from the target
  fine_window: 16    # near the target decide on a long window: the tracker noise averages down
  part_window: 60    # the cube is still most of the time; restarts when it jumps
  early_decision: 0.95  # decide on the fine window as soon as the mean is clearly in or out (t-test)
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
  - teach_approach: {holes: all, standoff_mm: 5, samples: 60}
  - insert: {holes: all, depth_mm: 20, control: pose}
