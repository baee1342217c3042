"""Datasets: recipes, the rendered-dataset writer and its jobs, COCO and LeRobot exports."""
