"""Simulated wheelchair: plant, sensors, rider, scenarios (pure) and CAN nodes (adapters)."""
