"""Pick a ROS_DOMAIN_ID that no participant on this machine is using.

Fast DDS gives participant ``p`` of domain ``d`` the unicast discovery port
``7400 + 250 d + 10 + 2 p`` (RTPS 2.x section 9.6.1.1, default port parameters).  A domain whose
participant 0 or 1 port cannot be bound on 127.0.0.1 is taken to be in use.  Ids stay in
1..100: 0 is everyone's default, and above about 101 the ports reach Linux's ephemeral range.

    python scripts/ros_domain.py          # prints a free id, starting from a random one
"""

from __future__ import annotations

import random
import socket
import sys

FIRST_ID = 1
LAST_ID = 100


def discovery_port(domain_id: int, participant_id: int = 0) -> int:
    """Unicast metatraffic port of ``participant_id`` in ``domain_id`` (PB=7400, DG=250, PG=2)."""
    return 7400 + 250 * domain_id + 10 + 2 * participant_id


def domain_in_use(domain_id: int) -> bool:
    """Whether a participant of ``domain_id`` holds one of the first two discovery ports."""
    for participant_id in (0, 1):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            try:
                sock.bind(("127.0.0.1", discovery_port(domain_id, participant_id)))
            except OSError:
                return True
    return False


def free_domain_id(start: int) -> int:
    """The first id in FIRST_ID..LAST_ID, cycling from ``start``, whose ports are free."""
    span = LAST_ID - FIRST_ID + 1
    for k in range(span):
        candidate = FIRST_ID + (start - FIRST_ID + k) % span
        if not domain_in_use(candidate):
            return candidate
    return FIRST_ID + (start - FIRST_ID) % span


def main() -> int:
    print(free_domain_id(random.randint(FIRST_ID, LAST_ID)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
