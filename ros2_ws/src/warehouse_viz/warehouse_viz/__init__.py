"""Views of the fleet for the person at the console (issue #26): RViz topics, terminal, GIFs."""
