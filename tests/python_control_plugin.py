"""pytest plugin: python-control's own tests with ``sorted_interconnect`` in
place of ``control.interconnect`` (used by tests/test_interconnect_suite.py)."""

import sys

import control

from wmr_control.loop.interconnect import sorted_interconnect

control.interconnect = sorted_interconnect
sys.modules["control.nlsys"].interconnect = sorted_interconnect
