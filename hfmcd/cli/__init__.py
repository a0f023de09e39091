"""Command-line interface (layer L5)."""
