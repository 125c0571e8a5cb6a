"""dpc plugin package dpc_fanuc (in progress)."""
