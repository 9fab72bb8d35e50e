"""haptic_driver."""
