"""exp1 of the warehouse experiments."""
