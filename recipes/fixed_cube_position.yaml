# Thesis experiment 1 (§6.1): dynamic position correction to insert four holes on
# different faces of a fixed cube. The hole centres are probed with a tracked hand
# probe (a circle through ≥ 4 points of each rim); only the position is corrected;
# the thesis's loop: RMS of 10 frames, correct every 10 frames (Tc = 10·Ts), PID.
schema_version: 1
name: fixed_cube_position
description: Experiment 1 of the thesis in the simulated cell, with the thesis's filter, wait and PID.
seed: 1
clock: simulated

devices:
  tracker: {plugin: sim, config: {dynamics: nominal}}
  robot: {plugin: sim, config: {dynamics: nominal}}

controller:
  plugin: pid          # Table 4.2 gains

models: {tool: tool, part: null}   # the cube carries no targets: its holes are probed
part: parts/thesis_cube.yaml

filter: {kind: rms, window: 10}
wait: {strategy: fixed, fixed_frames: 10}
tolerance: {position_mm: 0.05, orientation_deg: 0.05}

steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 10}
  - probe_holes: {holes: all, points: 8, standoff_mm: 5}
  - insert: {holes: all, depth_mm: 20, control: position}
