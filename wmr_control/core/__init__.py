"""wmr_control.core."""
