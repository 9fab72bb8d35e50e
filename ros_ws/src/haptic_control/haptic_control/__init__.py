"""haptic_control."""
