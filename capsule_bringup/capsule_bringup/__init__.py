"""Bring-up of the whole suite: the demo as a supervisor of its child processes."""
