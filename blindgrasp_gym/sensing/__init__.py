"""Sensing: what the fingertips and joints report (the only place the env reads contacts)."""
