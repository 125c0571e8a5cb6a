# A corner path with the tool turning along it (orientation `tangent`: the tool's x axis
# on the path's tangent, as for a knife, a seam or a nozzle that must face the way it
# goes): a 40 mm line, a quarter arc of radius 40 mm round the top hole H1 and a 40 mm
# line, 5 mm above the cube's top face, at 20 mm/s. Where a line meets the arc the turn
# rate steps from 0 to v/r (29 °/s here); `corner_blend_mm` ramps it over 10 mm.
#
#   dpc run recipes/follow_path_tangent.yaml --seed 3
#   .venv/bin/python benchmarks/bench_path.py --recipe recipes/follow_path_tangent.yaml --variants nominal:20
schema_version: 1
name: follow_path_tangent
description: A line, a quarter arc and a line with the tool turning along the path (tangent orientation), corrected while moving.
seed: 1
clock: simulated

devices:
  tracker:
    plugin: sim
    config:
      dynamics: nominal   # 29 Hz, 50 ms pipeline latency, AR(1) noise
  robot:
    plugin: sim
    config:
      dynamics: nominal   # 16 ms dead time, 33 ms servo lag, 10 Hz mode, 0.02 mm backlash

models: {tool: tool, part: cube}
part: parts/thesis_cube.yaml

estimator:
  response: nominal       # the cell's response model the path predictor uses
safety:
  max_step_mm: 10
  max_step_deg: 2
  max_total_mm: 10
  max_total_deg: 2
  tracking_timeout_s: 0.5

steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 20}
  - teach_tcp:
      point: [150, 150, 250]
      orientations: [[180, 0, 0], [170, 0, 0], [180, 10, 0], [190, -5, 30], [175, -10, -30]]
      max_rms_mm: 4.0
  - follow_path:
      id: corner
      segments:
        - line: {start: [-40, -40, 50.8], end: [0, -40, 50.8]}
        - arc: {hole: H1, radius_mm: 40, start_deg: -90, sweep_deg: 90}   # from (0, -40) to (40, 0)
        - line: {start: [40, 0, 50.8], end: [40, 40, 50.8]}
      speed_mm_s: 20
      standoff_mm: 5
      tool_z: [0, 0, -1]
      orientation: tangent
      corner_blend_mm: 10
      lead_in_mm: 10
      tolerance_mm: 0.1
