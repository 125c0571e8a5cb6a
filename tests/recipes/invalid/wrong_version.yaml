schema_version: 2
name: from_the_future
