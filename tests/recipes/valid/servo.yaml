# Thesis §4.3: servo to a fixed pose with two controllers in turn.
schema_version: 1
name: servo_compare
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim, config: {max_mm_per_itp: 0.2}}
controller: {plugin: deadbeat}
part: thesis_cube.part.yaml
uframe: [0, 0, 0, 0, 0, 0]
steps:
  - servo: {label: deadbeat, target: [0, 0, 300, 180, 0, 0], duration_s: 2}
  - servo:
      label: pid
      target: [0, 0, 300, 180, 0, 0]
      controller: {plugin: pid, config: {gains: {x: {kp: 1.2}}}}
