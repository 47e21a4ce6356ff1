"""The twin as an environment for learners (dm_control)."""
