"""A node process's teardown is bounded (hydro_node_common.main.TEARDOWN_S): Fast DDS can
deadlock while a participant is destroyed, and an orphaned node process then spun at 100 % of
a CPU for good. Here a node's destroy_node blocks, as the deadlock did, and the process still
ends, by SIGALRM, soon after the bound."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from hydro_bringup.running.shm import remove_orphans, shm_entries

SCRIPT = """
import sys, time
from rclpy.node import Node
from rclpy.task import Future
from hydro_node_common import main
main.TEARDOWN_S = 0.5

class Stuck(Node):
    def __init__(self):
        super().__init__("hydro_teardown_probe")
        self.finished = Future()
        self.finished.set_result(None)  # done at once: straight to the teardown

    def destroy_node(self):
        time.sleep(120)  # stands in for the deadlock
        return True

sys.exit(main.run_node_main("hydro_teardown_probe", Stuck, [sys.argv[0]], ()))
"""


def test_a_teardown_that_hangs_ends_by_sigalrm() -> None:
    before = shm_entries()
    start = time.monotonic()
    proc = subprocess.run([sys.executable, "-c", SCRIPT], env=dict(os.environ),
                          capture_output=True, timeout=60)
    assert proc.returncode == -signal.SIGALRM, proc.stderr.decode()[-2000:]
    assert time.monotonic() - start < 50  # not the 120 s the teardown would have taken
    remove_orphans(before)  # a process the kernel ended cannot remove its Fast DDS files


def test_a_teardown_that_ends_leaves_the_exit_code() -> None:
    """The bound is disarmed after a normal teardown: the node's own exit code comes out."""
    script = SCRIPT.replace("time.sleep(120)  # stands in for the deadlock",
                            "time.sleep(1.0)  # past the bound would be SIGALRM")
    script = script.replace("main.TEARDOWN_S = 0.5", "main.TEARDOWN_S = 5.0")
    script = script.replace("        return True", "        return super().destroy_node()")
    script = script.replace("self.finished.set_result(None)", "self.exit_code = 3\n"
                            "        self.finished.set_result(None)")
    proc = subprocess.run([sys.executable, "-c", script], env=dict(os.environ),
                          capture_output=True, timeout=60)
    assert proc.returncode == 3, proc.stderr.decode()[-2000:]
