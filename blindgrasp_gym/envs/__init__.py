"""BlindGraspEnv and its tasks."""
