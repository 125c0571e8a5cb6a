# Thesis experiment 2 (§6.2) with the example `udp_tracker` plugin: the moving-cube
# job of recipes/moving_cube_pose.yaml, but the tracker reads ART DTrack ASCII
# output (fr/ts/6dcal/6d lines) from UDP datagrams on loopback. The datagrams come
# from the plugin's in-process sender, a DTrack stand-in that watches the job's
# simulated cell (the `sim` robot's true tool and the cube) at 60 Hz with Gaussian
# noise. Real time (clock: real): about 30 s for the four holes.
#
#   pip install --no-build-isolation -e examples/dpc-udp-tracker
#   dpc run examples/dpc-udp-tracker/recipes/moving_cube_udp.yaml
#   dpc run examples/dpc-udp-tracker/recipes/moving_cube_udp.yaml --set steps.1.teach_approach.holes=[H1] --set steps.2.insert.holes=[H1]
#
# With a real DTrack: remove `sender`, set host/port to where DTrack's output
# setting sends (e.g. host: 0.0.0.0, port: 5000) and `bodies` to its body ids.
schema_version: 1
name: moving_cube_udp
description: Experiment 2 of the thesis with the udp_tracker (DTrack ASCII over loopback UDP, in-process sender, real time).
seed: 1
clock: real

devices:
  tracker:
    plugin: udp_tracker
    config:
      host: 127.0.0.1
      port: 0                     # the in-process sender sends to whichever port was free
      bodies: {0: tool, 1: cube}  # DTrack body id (from 0) → dpc model
      rate_hz: 60
      sender:
        rate_hz: 60
        noise_mm: [0.01, 0.008, 0.02]
        noise_deg: 0.003
        cell:                     # the `sim` tracker's placement of the part and sensor
          part_motion:
            step_between_holes_mm: 3.0
            step_between_holes_deg: 0.4
            drift_mm_s: [0.01, -0.01, 0.0]
  robot:
    plugin: sim
    config:
      jog_s: 2.0         # a quick operator (the job runs in real time)
      settle_s: 0.1
      speed_mm_s: 1000

controller:
  plugin: deadbeat

models: {tool: tool, part: cube}
part: ../../../recipes/parts/thesis_cube.yaml

filter:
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
  goal_position_mm: 0.02
  goal_orientation_deg: 0.02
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
