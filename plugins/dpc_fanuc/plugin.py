"""Hook implementations of dpc_fanuc (in progress: registers nothing yet)."""
