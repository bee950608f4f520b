"""wmr_control.studies."""
