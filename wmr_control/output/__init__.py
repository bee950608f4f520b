"""wmr_control.output."""
