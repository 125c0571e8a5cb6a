schema_version: 1
name: t
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
part: thesis_cube.part.yaml
steps:
  - teach_tcp: {point: [150, 150, 250], orientations: [[180, 0, 0], [160, 0, 0], [180, 20, 0]]}
  - teach_approach:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0]}
  - insert:
