"""caterpillar_bringup."""
