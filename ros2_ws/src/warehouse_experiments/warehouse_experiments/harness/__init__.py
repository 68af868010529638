"""harness of the warehouse experiments."""
