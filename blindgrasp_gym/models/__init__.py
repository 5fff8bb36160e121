"""Hand and object models built with mujoco.MjSpec from the thesis tables."""
