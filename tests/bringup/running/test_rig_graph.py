"""The rig's controllers by what they do in the graph (running.record_command), without ROS."""

from __future__ import annotations

import pytest

from hydro_bringup.running.record_command import GET_STATE, GraphNode, controllers, is_ours


def _node(name: str, *, pub: tuple[str, ...] = (), sub: tuple[str, ...] = (),
          lifecycle: bool = False) -> GraphNode:
    services = frozenset({(f"{name}/get_state", GET_STATE)} if lifecycle else set())
    return GraphNode(name, frozenset(pub), frozenset(sub), services)


CASES = {
    # case: (node, announced, a controller of the rig under /rig1?)
    "commands the valve": (_node("/rig1/a", pub=("/rig1/hydro/controller/command",)), (), True),
    "managed, takes the position": (_node("/rig1/b", sub=("/rig1/hydro/plant/position",),
                                          lifecycle=True), (), True),
    "managed, announced": (_node("/rig1/c", lifecycle=True), ("/rig1/c",), True),
    "managed, nothing of the rig": (_node("/rig1/d", lifecycle=True), (), False),
    "takes the position, not managed": (_node("/rig1/e", sub=("/rig1/hydro/plant/position",)),
                                        (), False),
    "another rig's": (_node("/rig2/f", pub=("/rig2/hydro/controller/command",)), (), False),
    "excluded (the plant)": (_node("/rig1/hydro_plant", pub=("/rig1/hydro/controller/command",)),
                             (), False),
}


@pytest.mark.parametrize("case", list(CASES))
def test_a_controller_is_what_it_does(case: str) -> None:
    node, announced, expected = CASES[case]
    found = controllers([node], "/rig1", announced, ("hydro_plant",))
    assert found == ([node.name.rsplit("/", 1)[1]] if expected else [])


def test_ours_has_every_parameter_of_hydro_controller() -> None:
    declared = ["variant", "k1", "Te"]
    assert is_ours({"variant": "nested_smc", "k1": 1.0, "Te": 2e-5, "extra": 0}, declared)
    assert not is_ours({"variant": "pi", "gain": 1.0}, declared)
    assert not is_ours({"k1": 1.0, "Te": 2e-5}, ["k1", "Te"])  # no law variant: not ours
