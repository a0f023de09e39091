"""Orchestration (layer L4): the fixed-rate loop and the daemon that owns it."""
