"""Plugin registries: entry points, errors, registration rules."""

from __future__ import annotations

import pytest

from sim_tasks.embodiments.aloha import AlohaEmbodiment
from sim_tasks.registry import EMBODIMENTS, EXPERTS, TASKS, Registry, UnknownNameError, expert_for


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


def test_expert_names_may_name_an_embodiment():
    reg: Registry = Registry("expert", "sim_tasks.no_such_group", qualified=True)
    reg.register("cube_transfer@aloha", int)
    assert "cube_transfer@aloha" in reg
    for bad in ("cube_transfer@", "a@b@c", "Cube@aloha"):
        with pytest.raises(ValueError, match="snake_case@snake_case"):
            reg.register(bad, int)
    with pytest.raises(ValueError, match="snake_case, got"):
        Registry("task", "sim_tasks.no_such_group").register("walk@h1_2", int)
    reg.unregister("cube_transfer@aloha")
    assert reg.names() == []
    with pytest.raises(UnknownNameError):
        reg.unregister("cube_transfer@aloha")


def test_every_task_has_an_expert_for_its_default_embodiment_and_experts_say_what_they_drive():
    for task in TASKS.names():
        cls = expert_for(task)
        assert cls is EXPERTS.get(task)
        assert TASKS.get(task).supported_embodiments[0] in cls.embodiments
    assert expert_for("walk", "h1_2") is EXPERTS.get("walk")
    with pytest.raises(UnknownNameError, match="drives embodiment 'aloha'"):
        expert_for("walk", "aloha")


def test_supported_embodiments_follow_the_registered_family_members():
    from sim_tasks.registry import embodiments_in_family

    class Stub(AlohaEmbodiment):
        name = "aloha_stub"

    class Owner:
        supported = embodiments_in_family("aloha")

    assert Owner.supported == ("aloha",) and Owner().supported == ("aloha",)
    EMBODIMENTS.register("aloha_stub", Stub)
    try:
        assert Owner.supported == ("aloha", "aloha_stub")
        assert TASKS.get("cube_transfer").supported_embodiments == ("aloha", "aloha_stub")
        assert "aloha_stub" not in TASKS.get("walk").supported_embodiments
    finally:
        EMBODIMENTS.unregister("aloha_stub")
    assert TASKS.get("cube_transfer").supported_embodiments == ("aloha",)
    assert repr(vars(Owner)["supported"]) == "embodiments_in_family('aloha')"
