"""Episodes in the simulator: exact features or vision in the loop, trials, protocol, recordings."""
