"""dpc plugin package dpc_stereo (in progress)."""
