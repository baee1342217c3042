"""Action-based state spaces: concentration ellipsoids, the state map and its builder."""
