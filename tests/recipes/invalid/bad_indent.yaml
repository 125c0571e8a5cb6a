schema_version: 1
devices:
  tracker: {plugin: sim}
 robot: {plugin: sim}
