"""The command arbitration rule (hydro_msgs_py.arbitration), without ROS."""

from __future__ import annotations

from hydro_msgs_py.arbitration import (
    ADMITTED,
    FOREIGN,
    NOT_ACTIVE,
    Announcement,
    CommandArbiter,
    announcement_values,
    replay,
)


def test_only_an_announced_active_controller_is_admitted() -> None:
    arbiter = CommandArbiter()
    assert arbiter.admit("/hydro_controller", 0) == FOREIGN  # nobody announced yet
    assert arbiter.announce(Announcement("/hydro_controller", "inactive"))  is False
    assert arbiter.admit("/hydro_controller", 0) == NOT_ACTIVE  # standby: never admitted
    assert arbiter.announce(Announcement("/hydro_controller", "active"))
    assert arbiter.admit("/hydro_controller", 5) == ADMITTED
    assert arbiter.admit("/rogue", 5) == FOREIGN
    assert arbiter.active() == ("/hydro_controller",)


def test_a_deactivated_controller_keeps_only_what_it_answered_before() -> None:
    arbiter = CommandArbiter()
    arbiter.announce(Announcement("/a", "active"))
    arbiter.announce(Announcement("/a", "inactive", last_answered=41))
    arbiter.announce(Announcement("/b", "active"))
    assert arbiter.admit("/a", 41) == ADMITTED  # still in flight when the state came
    assert arbiter.admit("/a", 42) == NOT_ACTIVE
    assert arbiter.admit("/b", 42) == ADMITTED
    assert arbiter.active() == ("/b",)


def test_rogues_are_the_publishers_that_never_announced() -> None:
    arbiter = CommandArbiter()
    arbiter.announce(Announcement("/a", "active"))
    arbiter.announce(Announcement("/b", "inactive"))
    assert arbiter.rogues(["/a", "/b", "/ros2cli", "/ros2cli"]) == ("/ros2cli",)


def test_a_controller_that_left_the_graph_is_forgotten_once_seen() -> None:
    arbiter = CommandArbiter()
    arbiter.announce(Announcement("/a", "active"))
    arbiter.announce(Announcement("/late", "active"))
    assert arbiter.forget_absent(["/a", "/plant"]) == ()  # /late: not discovered yet, kept
    assert arbiter.forget_absent(["/plant"]) == ("/a",)  # /a was there and is gone
    assert arbiter.admit("/a", 0) == FOREIGN
    assert arbiter.active() == ("/late",)


def test_last_answered_is_read_leniently() -> None:
    assert announcement_values({"last_answered": "17"}) == 17
    assert announcement_values({"last_answered": "x"}) == -1
    assert announcement_values({}) == -1


def test_replay_gives_the_currents_the_plant_applied() -> None:
    events = [
        ("/a", 0, 1.0),  # before its announcement: kept, then admitted
        Announcement("/a", "active"),
        ("/rogue", 1, 99.0),  # first, but never announced: refused for good
        ("/a", 1, 2.0),
        ("/a", 1, 2.5),  # a second command for sample 1: the first one stays
        Announcement("/a", "inactive", last_answered=1),
        ("/a", 2, 3.0),  # after its deactivation
        Announcement("/b", "active"),
        ("/b", 2, 4.0),
    ]
    applied, refused = replay(events)
    assert applied == {0: (1.0, "/a"), 1: (2.0, "/a"), 2: (4.0, "/b")}
    assert refused == {"/rogue": 1, "/a": 1}
