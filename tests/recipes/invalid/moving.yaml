# schema_version forgotten
name: moving
devices:
  tracker: {plugin: sim}
  robot: {plugin: sim}
