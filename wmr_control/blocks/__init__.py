"""wmr_control.blocks."""
