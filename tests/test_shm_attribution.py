"""The shm-leak check blames only this process tree: what a dead process of another run left
is not ours, and what nobody was seen mapping stays a leak (the check must still fail)."""

from __future__ import annotations

import mmap
import os

from support.ros import SHM_DIR, MappedBy, ShmWatch, shm_entries


def test_a_segment_seen_only_in_another_tree_is_theirs() -> None:
    seen = MappedBy(me=os.getpid())
    seen.add({os.getpid(): {"fastrtps_aa", "fastrtps_bb_el"}, 1: {"fastrtps_cc"}})
    assert not seen.only_others("fastrtps_aa")
    assert not seen.only_others("fastrtps_bb")  # the lock file names its segment
    assert seen.only_others("fastrtps_cc")
    assert not seen.only_others("fastrtps_never_seen")


def test_a_segment_both_trees_mapped_is_ours() -> None:
    seen = MappedBy(me=os.getpid())
    seen.add({1: {"fastrtps_dd"}})
    seen.add({os.getpid(): {"fastrtps_dd"}})
    assert not seen.only_others("fastrtps_dd")


def test_the_watch_sees_this_process_map_a_new_segment() -> None:
    path = SHM_DIR / f"fastrtps_shmwatch_test_{os.getpid()}"
    before = shm_entries()
    watch = ShmWatch(before, period_s=0.01)
    try:
        with open(path, "w+b") as f:
            f.truncate(4096)
            with mmap.mmap(f.fileno(), 4096):
                seen = watch.stop()
    finally:
        path.unlink()
    assert path.name in seen.ours and not seen.only_others(path.name)
