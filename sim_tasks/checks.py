"""Validation helpers for the frozen config dataclasses (tasks, embodiments, terrain, scanner).

A config's ``__post_init__`` calls them by field name; each raises a one-line ``ValueError`` that names the
field, the rule and the value given. Comparisons are written so that NaN fails every rule.
"""

from __future__ import annotations

import math


class ConfigChecks:
    """Mixin for config dataclasses: ``check_*`` methods that validate named fields (no fields of its own)."""

    def check_finite(self, *names: str) -> None:
        """ValueError unless each named field is a finite number (reward scales)."""
        for name in names:
            value = getattr(self, name)
            if not math.isfinite(value):
                raise ValueError(f"{name} must be a finite number, got {value}")

    def check_ranges(self, *names: str) -> None:
        """ValueError unless each named field is a (low, high) pair with low <= high."""
        for name in names:
            lo, hi = getattr(self, name)
            if not lo <= hi:
                raise ValueError(f"{name} must be (low, high) with low <= high, got {(lo, hi)}")

    def check_positive(self, *names: str) -> None:
        """ValueError unless each named field is > 0."""
        for name in names:
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"{name} must be positive, got {value}")

    def check_at_least(self, minimum: float, *names: str) -> None:
        """ValueError unless each named field is >= ``minimum`` (a count >= 1, a length >= 0)."""
        for name in names:
            value = getattr(self, name)
            if not value >= minimum:
                raise ValueError(f"{name} must be >= {minimum}, got {value}")

    def check_within(
        self,
        name: str,
        lo: float,
        hi: float,
        *,
        open_low: bool = False,
        open_high: bool = False,
        note: str = "",
    ) -> None:
        """ValueError unless the named field lies in the interval from ``lo`` to ``hi`` (closed unless
        ``open_low`` / ``open_high``); ``note`` follows the interval in the message (a unit, a reason)."""
        value = getattr(self, name)
        above = value > lo if open_low else value >= lo
        below = value < hi if open_high else value <= hi
        if not (above and below):
            interval = f"{'(' if open_low else '['}{lo}, {hi}{')' if open_high else ']'}"
            raise ValueError(f"{name} must be in {interval}{' ' + note if note else ''}, got {value}")
