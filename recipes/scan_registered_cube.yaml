# Hole insertion from a scan (design card: point-cloud cube registration). Instead of
# probing the hole centres (experiment 1) or teaching an approach pose per hole
# (experiment 2), the cube is scanned: the open3d registrar finds the part
# description in the cloud, measures the holes the scan shows and predicts the
# others, and every hole gets an approach target on the registered part. The
# targets are relative to the tracked cube, so they follow it when it is nudged
# between holes; then the loop corrects the tool to ±0.05 mm / ±0.05° and inserts.
#
# The scan (samples/clouds/scan_cube_sim.ply, from samples/clouds/generate.py) shows
# the cube at the pose the simulated cell gives it (part_pose below), seen by a
# scanner whose pose in the tracker's sensor frame is cloud2sensor.
#
#   dpc run recipes/scan_registered_cube.yaml
#   dpc register --cloud samples/clouds/scan_cube_sim.ply --part samples/clouds/parts/scan_cube.yaml
schema_version: 1
name: scan_registered_cube
description: Insert the four holes of a cube located by registering its description to a scan.
seed: 1
clock: simulated

devices:
  tracker:
    plugin: sim
    config:
      part_pose: [1100.0, 0.0, -250.0, 0.0, 0.0, 20.0]   # turned 20° on the table
      part_motion:
        step_between_holes_mm: 1.0     # nudged a little between holes: the targets follow
        step_between_holes_deg: 0.2
      dynamics: nominal
  robot:
    plugin: sim
    config: {dynamics: nominal}

controller:
  plugin: predictive

models: {tool: tool, part: cube}
part: ../samples/clouds/parts/scan_cube.yaml

estimator: {kind: kalman, response: nominal}
filter:
  kind: mean
  window: 4
  fine_window: 16
  part_window: 60
wait:
  strategy: until_consumed
  settle_frames: 0
tolerance:
  position_mm: 0.05
  orientation_deg: 0.05
  goal_position_mm: 0.01
  goal_orientation_deg: 0.01
safety:
  max_step_mm: 10
  max_step_deg: 2
  max_total_mm: 10
  max_total_deg: 2
  tracking_timeout_s: 1.0
  hole_timeout_s: 30

steps:
  # first, before anything moves: a bad cloud or an ambiguous registration stops the job here
  - register_part:
      cloud: ../samples/clouds/scan_cube_sim.ply
      cloud2sensor: [-430.0, -214.6625, 1368.4736, 0.2098, 42.0841, 26.842]   # scanner → tracker calibration
      registrar: {plugin: open3d}
      standoff_mm: 5
      samples: 60
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 20}
  - teach_tcp:
      point: [150, 150, 250]
      orientations: [[180, 0, 0], [170, 0, 0], [180, 10, 0], [190, -5, 30], [175, -10, -30]]
      max_rms_mm: 4.0
  - insert: {holes: all, depth_mm: 20, control: pose}
