schema_version: 1
name: t
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
part: parts/nowhere.yaml
steps:
  - teach_uframe: {origin: [100, 100, 350, 180, 0, 0]}
