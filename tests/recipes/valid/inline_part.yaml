# Experiment 2 of the thesis (moving cube, pose control), every section written out.
schema_version: 1
name: moving_cube_pose
description: approach poses taught relative to the tracked cube, pose control
seed: 3
clock: simulated
devices:
  tracker:
    plugin: sim
    config:
      noise_scale: 1.0
  robot:
    plugin: fanuc_dpm
    config:
      max_mm_per_itp: 0.2
controller:
  plugin: pid
  config:
    gains:
      x: {kp: 0.6, ki: 0.05}
      w: {kp: 0.4}
models: {tool: tool, part: cube}
part:
  name: cube
  size: [101.6, 101.6, 101.6]
  holes:
    - {id: H1, center: [0, 0, 50.8], axis: [0, 0, -1]}
    - {id: H2, center: [-50.8, 0, 0], axis: [1, 0, 0]}
    - {id: H3, center: [0, -50.8, 0], axis: [0, 1, 0]}
    - {id: H4, center: [0, 50.8, 0], axis: [0, -1, 0], diameter: 12.0, depth: 20}
tcp: [0, 0, 150, 0, 0, 0]
filter: {kind: mean, window: 10}
wait: {strategy: until_consumed, settle_frames: 1}
tolerance: {position_mm: 0.05, orientation_deg: 0.05}
safety: {max_step_mm: 10, max_total_mm: 10}
rounds: 2
steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 20}
  - teach_tcp:
      point: [150, 150, 250]
      orientations: [[180, 0, 0], [160, 0, 0], [180, 20, 0]]
  - teach_approach: {holes: [H1, H2, H3, H4], standoff_mm: 5}
  - insert: {holes: all, depth_mm: 20, control: pose, pin_diameter_mm: 10}   # fits the 12 mm H4
