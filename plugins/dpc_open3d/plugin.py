"""Hook implementations of dpc_open3d (in progress: registers nothing yet)."""
