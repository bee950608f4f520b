"""wmr_control.engine."""
