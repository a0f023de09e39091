"""Parameters: one declared schema for every tunable (schema, L0) and their files (store, L3)."""
