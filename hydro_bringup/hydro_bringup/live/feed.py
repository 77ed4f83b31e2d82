"""The composed rig's feed of the live view: a thread that takes the loop's newest sample (the
one the faces publish at the monitoring rate) at the live rate and serves it as the faces'
messages, so that the loop's thread does nothing for it; docs/foxglove/README.md.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from hydro_bringup.composed.node_faces import Sample
from hydro_bringup.live.server import LiveServer
from hydro_msgs_py import bag, cdr, convert, topics
from hydro_msgs_py.qos import LOCKSTEP


def sample_messages(sample: Sample, te_ns: int, S: float, ideal: bool, timing: str,
                    sender: str) -> list[tuple[str, bytes]]:
    """(topic, CDR bytes) of ``sample`` as the faces publish it (composed.node_faces.monitor): truth
    and /clock (lockstep) always, the measurement, pressure, estimate and command of a sample
    the sensor gave (the command only where a controller commanded it)."""
    k = sample.k
    x1, x2, x3 = sample.x
    out = [(topics.TRUTH, cdr.truth_cdr(k, te_ns, x1, x2, x3, S))]
    if timing == LOCKSTEP:
        out.append((topics.CLOCK, cdr.clock_cdr(*cdr.stamp(k, te_ns))))
    if not sample.fresh:
        return out
    out += [(topics.PRESSURE_DIFFERENCE,
             bag.serialize(convert.pressure_msg(k, te_ns, sample.pressure))),
            (topics.POSITION, cdr.position_cdr(k, te_ns, sample.y, x2 if ideal else None)),
            (topics.ESTIMATE, cdr.estimate_cdr(k, te_ns, *sample.z_hat))]
    if sample.commanded:
        out.append((topics.COMMAND, cdr.command_cdr(k, te_ns, sample.u, sender)))
    return out


class SampleFeed:
    """Every 1/``rate`` s of wall time, the newest sample ``latest()`` gives (None: none yet)
    to ``server``, each sample once; ``sender()``: the controller commanding it."""

    def __init__(self, server: LiveServer, latest: Callable[[], Sample | None],
                 sender: Callable[[], str], te: float, S: float, ideal: bool, timing: str,
                 rate: float) -> None:
        self.server, self._latest, self._sender = server, latest, sender
        self._args = (convert.period_ns(te), S, ideal, timing)
        self._period = 1.0 / rate
        self.samples = 0  # samples served
        self._last = -1  # the last sample served
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="hydro-live-feed", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self._period):
            self._serve_newest()

    def _serve_newest(self) -> None:
        sample = self._latest()
        if sample is None or sample.k == self._last:
            return
        self._last = sample.k
        stamp = sample.k * self._args[0]
        for topic, data in sample_messages(sample, *self._args, self._sender()):
            self.server.send(topic, data, stamp)
        self.samples += 1

    def close(self) -> None:
        """Stop, once the newest sample is served (a run shorter than a period has one)."""
        self._stop.set()
        self._thread.join()
        self._serve_newest()


__all__ = ["SampleFeed", "sample_messages"]
