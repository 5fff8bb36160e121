"""The thesis mathematics as pure NumPy functions (no MuJoCo state)."""
