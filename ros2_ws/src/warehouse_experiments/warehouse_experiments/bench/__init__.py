"""bench of the warehouse experiments."""
