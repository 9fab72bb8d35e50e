"""virtual_env."""
