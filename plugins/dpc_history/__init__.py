"""dpc's run history (SQLite or PostgreSQL) and live operator view (a web page fed by
Server-Sent Events), as a plugin on the engine's lifecycle hooks."""
