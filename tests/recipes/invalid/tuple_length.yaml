schema_version: 1
name: t
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
part: thesis_cube.part.yaml
uframe: [0, 0, 0, 0, 0]
tcp: 0, 0, 150, 0, 0, 0
steps:
  - teach_tcp:
      point: [150, 150, 250]
      orientations: [[180, 0, 0], [160, 0], [180, 20, 0]]
