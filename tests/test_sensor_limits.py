"""Encoder counts past any encoder are refused by name (probe: 10**400 gave a
raw OverflowError, 2**70 a guard failure at 0.57 s)."""

from __future__ import annotations

import pytest

from wmr_control.blocks.sensors import MAX_ENCODER_COUNTS, Sensors


@pytest.mark.parametrize(
    ("counts", "shown"),
    [(10**400, r"about 10\^400"), (2**70, str(2**70)), (MAX_ENCODER_COUNTS + 1, str(2**32 + 1))],
    ids=["10**400", "2**70", "2**32+1"],
)
def test_encoder_counts_past_the_limit_are_refused(counts, shown):
    with pytest.raises(ValueError, match=rf"encoder_counts = {shown} is invalid: must be at most"):
        Sensors(encoder_counts=counts)


def test_the_limit_keeps_every_count_an_exact_double():
    assert Sensors(encoder_counts=MAX_ENCODER_COUNTS).encoder_counts == 2**32
    revolutions = 2**21
    assert float(MAX_ENCODER_COUNTS * revolutions) == MAX_ENCODER_COUNTS * revolutions
    assert MAX_ENCODER_COUNTS * revolutions <= 2**53
