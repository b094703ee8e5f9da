"""segment_controller."""
