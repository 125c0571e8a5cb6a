# A user's own part: a 150×100×60 mm block with three holes (recipes/parts/block.yaml)
# and no model names anywhere: the tracker model of the part is the part's name.
schema_version: 1
name: block_job
seed: 2
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
part: ../../../recipes/parts/block.yaml
steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0], distance_mm: 200, samples: 20}
  - teach_tcp:
      point: [150, 150, 250]
      orientations: [[180, 0, 0], [170, 0, 0], [180, 10, 0], [190, -5, 30], [175, -10, -30]]
      max_rms_mm: 4.0
  - teach_approach: {holes: all, standoff_mm: 5, samples: 20}
  - insert: {holes: all, depth_mm: 20}
