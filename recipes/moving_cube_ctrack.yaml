# Thesis experiment 2 (§6.2) over the C-Track stream: the moving-cube job of
# moving_cube_pose.yaml, but the tracker is the `ctrack` plugin reading the
# dpc-ctrack/1 stream over loopback TCP from an in-process C-Track emulator that
# watches the job's simulated cell (the `sim` robot's true tool and the cube) at
# 29 Hz with the static noise of thesis §3.4. The cell carries a dynamic reference
# (thesis §3.3) and every pose is taken relative to it, so the sensor may drift.
# It runs in real time (clock: real).
#
#   dpc run recipes/moving_cube_ctrack.yaml
#   dpc run recipes/moving_cube_ctrack.yaml --set steps.1.teach_approach.holes=[H1] --set steps.2.insert.holes=[H1]
#   dpc run recipes/moving_cube_ctrack.yaml --set devices.tracker.config.emulator.dynamics=ideal \
#       --set devices.robot.config.dynamics=ideal --set estimator.response=ideal   # the ideal cell
#
# The cell is `nominal`: the C-Track emulator's pipeline takes 50 ms and its noise is
# correlated frame to frame; the arm lags and rings (see plugins/dpc_sim/README.md).
# After each jog or move the teach steps wait until the stream shows the tool still
# (`still:` of teach_uframe / teach_approach).
schema_version: 1
name: moving_cube_ctrack
description: Experiment 2 of the thesis with the C-Track stream over loopback (in-process emulator, real time).
seed: 1
clock: real

devices:
  tracker:
    plugin: ctrack
    config:
      host: 127.0.0.1
      port: 0                       # the emulator takes any free loopback port
      reference: ref                # dynamic referencing: poses relative to the reference model
      models: [tool, cube, ref]
      emulator:
        reference: {name: ref, pose: [1000, 300, -400, 0, 0, 0]}
        sensor_motion:
          drift_mm_s: [0.02, -0.01, 0.0]   # the tripod creeps; referencing removes it
        part_motion:
          step_between_holes_mm: 3.0
          step_between_holes_deg: 0.4
          drift_mm_s: [0.01, -0.01, 0.0]
        dynamics: nominal            # 50 ms pipeline latency, AR(1) noise (§3.4's 10-frame wander)
  robot:
    plugin: sim
    config:
      dynamics: nominal  # 16 ms dead time, 33 ms servo lag, 10 Hz mode, 0.02 mm backlash
      jog_s: 0.3         # a quick operator (the job runs in real time): the arm still rings
      settle_s: 0.1      # when the jog ends; the teach steps wait until it is still
      speed_mm_s: 1000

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
  - teach_approach: {holes: all, standoff_mm: 5, samples: 30}
  - insert: {holes: all, depth_mm: 20, control: pose}
