"""dpc plugin package dpc_open3d (in progress)."""
