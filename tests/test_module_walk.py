"""benchmarks/analyses/module_walk.py: the walk's move counts and its attribute-read test."""

from __future__ import annotations

import sys

sys.path.insert(0, "benchmarks/analyses")

import module_walk  # noqa: E402


def _call(caller_module, callee_module, attribute=False):
    return dict(caller_module=caller_module, caller="f", callee_module=callee_module, callee="g", attribute=attribute)


def test_counts_each_kind_of_move_from_the_start_module():
    calls = [
        _call("a.py", "a.py"),  # stay in the start module
        _call("a.py", "b.py"),  # new room
        _call("b.py", "c.py"),  # new room
        _call("a.py", "b.py", attribute=True),  # climb back up to a, then return to b (an attribute read)
        _call("b.py", "a.py"),  # return to the start module
    ]
    counts = module_walk.count_moves(calls, start="a.py")
    assert counts["functions_read"] == 6
    assert (counts["stays"], counts["new_rooms"], counts["returns_to_a_room"]) == (1, 2, 2)
    assert counts["climbs_back_up"] == 1
    assert counts["returns_by_attribute_read"] == 1
    assert counts["entries"] == {"b.py": 2, "c.py": 1, "a.py": 1}


def test_a_new_room_read_through_a_property_is_not_a_return():
    counts = module_walk.count_moves([_call("a.py", "b.py", attribute=True)], start="a.py")
    assert (counts["new_rooms"], counts["returns_to_a_room"], counts["returns_by_attribute_read"]) == (1, 0, 0)


def test_property_getters_are_told_from_methods_and_functions():
    policy = "dlsrl_jax/generator/policy.py"
    assert module_walk.is_property(policy, "FrozenPolicy.horizon")
    assert not module_walk.is_property(policy, "FrozenPolicy.sample")
    assert not module_walk.is_property(policy, "init_policy")
    assert not module_walk.is_property(policy, "make.<locals>.init")
    assert not module_walk.is_property(policy, "FrozenPolicy.no_such_name")
