"""2D mapping: occupancy counts in sub-maps over a global cell index space."""
