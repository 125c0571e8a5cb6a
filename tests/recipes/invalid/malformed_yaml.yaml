schema_version: 1
name: broken
description: this: is not allowed
