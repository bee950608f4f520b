"""wmr_control.loop."""
