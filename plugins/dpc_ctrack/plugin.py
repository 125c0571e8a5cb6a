"""Hook implementations of dpc_ctrack (in progress: registers nothing yet)."""
