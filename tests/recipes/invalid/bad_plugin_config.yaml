schema_version: 1
name: t
devices:
  tracker: {plugin: sim, config: {noise: 0}}
  robot:
    plugin: sim
    config:
      max_mm_per_itp: -1
controller:
  plugin: pid
  config:
    gains: {x: {kp: fast}}
part: thesis_cube.part.yaml
steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0]}
