"""dpc plugin package dpc_ctrack (in progress)."""
