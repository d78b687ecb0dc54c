"""realtime loop (WIP)."""
