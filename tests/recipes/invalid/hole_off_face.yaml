schema_version: 1
name: t
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
part:
  name: cube
  holes:
    - {id: H1, center: [0, 0, 50.8], axis: [0, 0, -1]}
    - {id: H2, center: [0, 0, 40], axis: [0, 0, -1]}
steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0]}
