"""Tables the kernels and the Python readers share: observation layouts, reward terms, metrics, robot specs, the
paper's numbers (no simulator)."""
