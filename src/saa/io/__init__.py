"""Input and output: frame sources, flight folders, result files (outside the flight core)."""
