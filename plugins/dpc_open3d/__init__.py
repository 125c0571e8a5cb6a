"""dpc plugin package dpc_open3d: the ``open3d`` point-cloud registrar (a part
description registered to a partial scan: pose, symmetry resolved by the holes, hole
centres and axes measured) and the ``dpc register`` command. See README.md."""
