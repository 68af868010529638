"""Bringup of the fleet: the supervised process launcher, launch files, fleet and scenario files."""
