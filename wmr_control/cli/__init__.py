"""The command line: ``wmr-control``."""
