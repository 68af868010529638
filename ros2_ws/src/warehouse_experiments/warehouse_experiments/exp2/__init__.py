"""exp2 of the warehouse experiments."""
