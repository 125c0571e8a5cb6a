"""Hook implementations of dpc_stereo (in progress: registers nothing yet)."""
