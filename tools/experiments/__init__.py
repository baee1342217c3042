"""Experiments: Table 1 and its findings, robustness sweeps, the memory study, the demo."""
