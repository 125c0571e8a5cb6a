# Experiment 1 of the thesis: a fixed, untracked cube; the hole centres are
# probed; position-only control. The user frame is known from an earlier teach.
schema_version: 1
name: fixed_cube_position
devices:
  tracker: {plugin: sim, config: {noise_scale: 0.5}}
  robot: {plugin: sim}
controller: {plugin: direct}
models: {tool: tool, part: null}
part: thesis_cube.part.yaml
uframe: [812.5, -240.0, 1530.0, 0.5, -0.25, 90.0]
steps:
  - probe_holes: {holes: all, points: 8, standoff_mm: 5}
  - insert: {control: position}
