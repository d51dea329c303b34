"""Plugin registries: entry points, errors, registration rules."""

from __future__ import annotations

import pytest

from sim_tasks.embodiments.aloha import AlohaEmbodiment
from sim_tasks.registry import EMBODIMENTS, EXPERTS, TASKS, Registry, UnknownNameError


def test_builtin_plugins_come_from_entry_points():
    assert EMBODIMENTS.get("aloha") is AlohaEmbodiment
    assert "cube_transfer" in TASKS and "cube_transfer" in EXPERTS
    # every task has an expert and names an embodiment that is registered
    for name in TASKS.names():
        assert name in EXPERTS
        for emb in TASKS.get(name).supported_embodiments:
            assert emb in EMBODIMENTS


def test_unknown_name_lists_known_ones():
    with pytest.raises(UnknownNameError, match="known: .*aloha"):
        EMBODIMENTS.get("atlas")


def test_register_rules():
    reg: Registry = Registry("thing", "sim_tasks.no_such_group")
    reg.register("my_thing", int)
    assert reg.get("my_thing") is int and reg.names() == ["my_thing"]
    with pytest.raises(ValueError, match="snake_case"):
        reg.register("MyThing", int)
    with pytest.raises(ValueError, match="already registered"):
        reg.register("my_thing", float)


def test_aloha_is_not_assumed_anywhere_in_sizes():
    emb = AlohaEmbodiment()
    assert len(emb.action_names) == 14 and emb.floating_base is False
    assert emb.limb_action_slice("right") == slice(7, 13) and emb.gripper_action_index("left") == 6
    with pytest.raises(ValueError, match="unknown effector"):
        emb.limb_action_slice("tail")
