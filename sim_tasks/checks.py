"""Validation helpers for the frozen config dataclasses (tasks, embodiments, terrain, scanner).

A config's ``__post_init__`` calls them by field name; each raises a one-line ``ValueError`` that names the
field, the rule and the value given. Comparisons are written so that NaN fails every rule.

A rule that concerns one field alone can be declared with the field instead: ``positive``, ``at_least`` and
``within`` give a dataclass field its default and its rule, and ``check_declared`` (which ``TaskConfig``
calls) applies every declared rule. A subclass that overrides such a field's default keeps the rule.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

#: the field-metadata key under which ``positive`` / ``at_least`` / ``within`` store a field's rule
RULE = "sim_tasks.check"

Rule = Callable[["ConfigChecks", str], None]


def _ruled[T](default: T, rule: Rule) -> T:
    return dataclasses.field(default=default, metadata={RULE: rule})


def positive[T](default: T) -> T:
    """A field with ``default`` that must be > 0 (``ConfigChecks.check_positive``)."""
    return _ruled(default, lambda cfg, name: cfg.check_positive(name))


def at_least[T](minimum: float, *, default: T) -> T:
    """A field with ``default`` that must be >= ``minimum`` (``ConfigChecks.check_at_least``)."""
    return _ruled(default, lambda cfg, name: cfg.check_at_least(minimum, name))


def within[T](lo: float, hi: float, *, default: T, **bounds: bool | str) -> T:
    """A field with ``default`` that must lie between ``lo`` and ``hi``: ``ConfigChecks.check_within``, whose
    keywords (``open_low``, ``open_high``, ``note``) ``bounds`` passes on."""
    return _ruled(default, lambda cfg, name: cfg.check_within(name, lo, hi, **bounds))


class ConfigChecks:
    """Mixin for config dataclasses: ``check_*`` methods that validate named fields (no fields of its own)."""

    def check_declared(self) -> None:
        """Apply the rules declared with the fields (``positive``, ``at_least``, ``within``), in field order.

        The rules come from every dataclass in the MRO, so a subclass that gives a field a new default
        without restating its rule is still checked.
        """
        rules: dict[str, Rule] = {}
        for cls in reversed(type(self).__mro__):
            for f in getattr(cls, "__dataclass_fields__", {}).values():
                if RULE in f.metadata:
                    rules[f.name] = f.metadata[RULE]
        for f in dataclasses.fields(self):  # type: ignore[arg-type]  (a mixin of dataclasses)
            if f.name in rules:
                rules[f.name](self, f.name)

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
