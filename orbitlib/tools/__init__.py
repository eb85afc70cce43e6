"""Infrastructure shared by every layer: the disk cache and the parallel map (no mathematics here)."""
