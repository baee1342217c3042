"""The image pipeline: colour filter, edges, ball and goal measurement, feature vector."""
