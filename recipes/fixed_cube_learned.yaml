# Thesis §6.1.1 on experiment 1: the fixed cube with learned-pose reuse. Round 1
# corrects each probed hole with the thesis's PID loop and learns the corrected
# commanded pose in the user frame; round 2 starts from it (thesis: 3.58 s → 1.62 s).
#
#   dpc run recipes/fixed_cube_learned.yaml
schema_version: 1
name: fixed_cube_learned
description: Experiment 1 with learned-pose reuse over two rounds (thesis §6.1.1).
rounds: 2
seed: 1
clock: simulated

devices:
  tracker: {plugin: sim, config: {dynamics: nominal}}
  robot: {plugin: sim, config: {dynamics: nominal}}

controller:
  plugin: learned
  config:
    inner: {plugin: pid}            # Table 4.2 gains
    file: learned/fixed_cube_learned.json

models: {tool: tool, part: null}   # the cube carries no targets: its holes are probed
part: parts/thesis_cube.yaml

filter: {kind: rms, window: 10}
wait: {strategy: fixed, fixed_frames: 10}
tolerance: {position_mm: 0.05, orientation_deg: 0.05}

steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 10}
  - probe_holes: {holes: all, points: 8, standoff_mm: 5}
  - insert: {holes: all, depth_mm: 20, control: position}
