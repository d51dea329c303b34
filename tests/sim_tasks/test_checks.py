"""sim_tasks.checks.ConfigChecks: the one-line validation messages every config shares, NaN refused."""

from __future__ import annotations

import math
from dataclasses import dataclass

import pytest

from sim_tasks.checks import ConfigChecks, at_least, positive, within
from sim_tasks.embodiments.aloha import AlohaConfig
from sim_tasks.tasks.locomotion import WalkAndReachConfig
from sim_tasks.tasks.pour import PourConfig
from sim_tasks.tasks.towel_fold import TowelFoldConfig
from sim_tasks.terrain import HeightScanConfig, TerrainConfig


@dataclass(frozen=True)
class Probe(ConfigChecks):
    value: float = 1.0
    span: tuple[float, float] = (0.0, 1.0)


@pytest.mark.parametrize(
    ("check", "good", "bad", "message"),
    [
        (lambda c: c.check_positive("value"), 0.5, 0.0, "must be positive, got 0.0"),
        (lambda c: c.check_at_least(1, "value"), 1.0, 0.5, "must be >= 1, got 0.5"),
        (lambda c: c.check_finite("value"), -3.0, math.inf, "must be a finite number, got inf"),
        (lambda c: c.check_within("value", 0, 1), 1.0, 1.5, "must be in [0, 1], got 1.5"),
        (lambda c: c.check_within("value", 0, 1, open_low=True), 1.0, 0.0, "must be in (0, 1], got 0.0"),
        (lambda c: c.check_within("value", 0, 1, open_high=True), 0.0, 1.0, "must be in [0, 1), got 1.0"),
        (
            lambda c: c.check_within("value", 4, 32, note="vertices per side"),
            32,
            3,
            "must be in [4, 32] vertices per side, got 3",
        ),
    ],
)
def test_messages_name_the_field_the_rule_and_the_value(check, good, bad, message):
    check(Probe(value=good))
    with pytest.raises(ValueError) as err:
        check(Probe(value=bad))
    assert str(err.value) == f"value {message}"


def test_bounds_are_inclusive_unless_open():
    Probe(value=0.0).check_within("value", 0, 1)
    Probe(value=1.0).check_within("value", 0, 1)
    Probe(value=1.0).check_at_least(1, "value")
    with pytest.raises(ValueError, match=r"span must be \(low, high\) with low <= high, got \(2.0, 1.0\)"):
        Probe(span=(2.0, 1.0)).check_ranges("span")
    Probe(span=(1.0, 1.0)).check_ranges("span")


@pytest.mark.parametrize(
    "check",
    [
        lambda c: c.check_positive("value"),
        lambda c: c.check_at_least(0, "value"),
        lambda c: c.check_within("value", 0, 2),
        lambda c: c.check_finite("value"),
    ],
)
def test_nan_fails_every_rule(check):
    with pytest.raises(ValueError, match="got nan"):
        check(Probe(value=math.nan))
    with pytest.raises(ValueError, match="low <= high"):
        Probe(span=(math.nan, 1.0)).check_ranges("span")


@pytest.mark.parametrize(
    ("config", "field"),
    [
        (PourConfig, "water_mass_kg"),
        (TowelFoldConfig, "towel_mass_kg"),
        (TerrainConfig, "start_back_m"),
        (HeightScanConfig, "resolution_m"),
        (AlohaConfig, "finger_travel_m"),
    ],
)
def test_configs_refuse_a_nan_setting(config, field):
    with pytest.raises(ValueError, match=f"^{field} must be .*got nan$"):
        config(**{field: math.nan})


@dataclass(frozen=True)
class Declared(ConfigChecks):
    count: int = at_least(1, default=2)
    gain: float = positive(0.5)
    share: float = within(0, 1, default=0.25, open_high=True, note="of the total")

    def __post_init__(self) -> None:
        self.check_declared()


@dataclass(frozen=True)
class Overridden(Declared):
    gain: float = 3.0  # a new default without the rule: Declared's rule still holds


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"count": 0}, "count must be >= 1, got 0"),
        ({"gain": 0.0}, "gain must be positive, got 0.0"),
        ({"share": 1.0}, "share must be in [0, 1) of the total, got 1.0"),
        ({"share": math.nan}, "share must be in [0, 1) of the total, got nan"),
    ],
)
def test_rules_declared_with_the_fields_give_the_check_messages(options, message):
    assert Declared().gain == 0.5 and Overridden().gain == 3.0  # the declared defaults
    for config in (Declared, Overridden):
        with pytest.raises(ValueError) as err:
            config(**options)
        assert str(err.value) == message


def test_a_task_config_checks_a_declared_rule_after_a_subclass_default():
    # push_mps is declared >= 0 on WalkConfig; WalkAndReachConfig only changes its default
    assert WalkAndReachConfig().push_mps == 0.03
    with pytest.raises(ValueError, match=r"^push_mps must be >= 0, got -0.1$"):
        WalkAndReachConfig(push_mps=-0.1)
