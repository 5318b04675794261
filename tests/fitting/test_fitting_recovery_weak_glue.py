"""Parameter recovery through the whole chain (see test_fitting_recovery.py): weak glue that dries fast."""

from __future__ import annotations


def test_recovers_weak_glue_and_fast_evaporation_within_5_percent(recover):
    """(0.05, 160 /s): chosen before the coverage study and not among its clips."""
    recover(0.05, 160.0)
