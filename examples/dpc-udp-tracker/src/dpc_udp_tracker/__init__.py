"""dpc-udp-tracker: an example third-party dpc plugin — a tracker reading ART DTrack
ASCII output (6-DoF bodies) from UDP datagrams. See README.md."""

__version__ = "0.1.0"
