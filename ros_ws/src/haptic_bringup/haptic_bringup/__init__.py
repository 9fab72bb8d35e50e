"""Bring-up of the haptic graph: launch description and the paper experiment session."""
