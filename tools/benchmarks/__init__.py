"""Benchmarks (``lfe bench``): medians of repeated runs as ratios; the cluster estimate."""
