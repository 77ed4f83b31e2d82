"""The rig across two hosts: the plant and ``hydro record`` on one, the observer and the
controller on the other, as docs/deployment.md runs them. The hosts are two network namespaces
joined by a veth pair (support.netns), each made and removed by its test; DDS goes over UDP on
that link only (config/fastdds_two_hosts.xml: no shared memory, no other interface).

- lockstep: the bag's truth and commands equal a one-host run's, bit for bit;
- realtime at 1 kHz: the bag complete up to what the plant published, the latency reported;
- the cable pulled for 200 ms: the watchdog trips, the loop recovers, and the summary, the
  status line and the bag name the trip, its samples and how long the commands stopped.

Timing verdicts are the run's own (a 1 kHz run over this shared machine may be DEGRADED).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from hydro_bringup.analysis.bagdata import load_bag
from hydro_bringup.analysis.redrive import sample_time_ns
from hydro_bringup.analysis.run_config import read_records
from hydro_bringup.closed_loop.scenario import CONTROLLER, OBSERVER, PLANT
from hydro_bringup.rig.verdict import watchdog_trips
from hydro_bringup.running.record_command import recording_overrides
from hydro_msgs_py import bag, topics
from hydro_msgs_py.scenario import dump_params_file, load_params_file
from hydro_node_common import sched

from support import netns

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "fig5.yaml"
LOCKSTEP_DURATION = 0.05  # 2500 samples of Te = 20 us
REALTIME_TE = 0.001  # 1 kHz
REALTIME_DURATION = 2.0  # 2000 samples
PULL_AFTER_S = 0.5  # the cable is pulled this long after the plant's sample 0 ...
PULL_S = 0.2  # ... for this long
WATCHDOG_TIMEOUT = 0.05  # the plant's default watchdog.timeout
WAIT_S = 120.0  # longest wait for a run (the recorder's own --wait is shorter)
# where each node runs: the plant (and the recorder) on host a, the others on host b
NODES = {PLANT: ("hydro_plant.node", "a"), OBSERVER: ("hydro_observer.node", "b"),
         CONTROLLER: ("hydro_controller.node", "b")}

REASON = netns.unavailable()
pytestmark = pytest.mark.skipif(REASON is not None,
                                reason=f"two hosts cannot be made here: {REASON}")


@pytest.fixture
def hosts() -> Iterator[netns.TwoHosts]:
    """Two hosts of this test's own, removed afterwards (its processes stopped first)."""
    with netns.TwoHosts() as made:
        yield made


@dataclass(frozen=True)
class Across:
    """A run across the two hosts: ``hydro record``'s exit code and summary, its bag, and the
    link's counters at host a's end when it ended."""

    returncode: int
    summary: str
    bag: Path
    counters: dict[str, int]
    logs: Path

    def explain(self) -> str:
        """The summary and every log's tail, for an assertion's message."""
        tails = [f"--- {log.name}\n" + "\n".join(log.read_text(errors="replace")
                                                 .splitlines()[-8:])
                 for log in sorted(self.logs.glob("*.log"))]
        return "\n".join([self.summary, *tails])


def scenario(tmp: Path, **values: object) -> Path:
    """fig5 with ``values`` in its '/**' section (Te, timing), as a file of its own."""
    per_node = load_params_file(CONFIG)
    per_node["/**"].update(values)
    out = tmp / "fig5.yaml"
    dump_params_file(per_node, out)
    return out


def host_env(hosts: netns.TwoHosts, host: netns.Host, tmp: Path, realtime: bool
             ) -> dict[str, str]:
    """A host's environment, as docs/deployment.md sets it: the two-host profile filled in
    for it, discovery left to the profile (SUBNET), this run's domain; realtime, SCHED_FIFO
    for the nodes (HYDRO_RT_PRIORITY, as ``hydro run`` takes it for a realtime run)."""
    profile = netns.fastdds_profile(host, hosts.peer(host), tmp / f"fastdds_{host.ns}.xml")
    env = dict(os.environ)
    env.update(ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", FASTRTPS_DEFAULT_PROFILES_FILE=str(profile),
               FASTDDS_DEFAULT_PROFILES_FILE=str(profile), PYTHONUNBUFFERED="1")
    env.pop("ROS_STATIC_PEERS", None)
    env[sched.PRIORITY_ENV] = str(sched.DEFAULT_PRIORITY if realtime else 0)
    return env


def run_across(hosts: netns.TwoHosts, tmp: Path, config: Path, duration: float,
               during: Callable[[Path], None] | None = None) -> Across:
    """The three nodes by hand (the plant held for the recorder, every publisher counting it)
    and ``hydro record`` beside the plant; ``during(plant_log)`` while it runs."""
    logs = tmp / "logs"
    logs.mkdir()
    host = {"a": hosts.a, "b": hosts.b}
    realtime = load_params_file(config)["/**"].get("timing") == "realtime"
    env = {h.ns: host_env(hosts, h, tmp, realtime) for h in (hosts.a, hosts.b)}
    for name, params in recording_overrides(config, duration).items():
        module, where = NODES[name]
        overrides = tmp / f"overrides_{name}.yaml"
        dump_params_file({f"/{name}": params}, overrides)
        hosts.spawn(host[where], [sys.executable, "-m", module, "--ros-args", "--params-file",
                                  str(config), "--params-file", str(overrides)],
                    env[host[where].ns], logs / f"{name}.log")
    out = tmp / "bag"
    summary = logs / "record.log"
    recorder = hosts.spawn(hosts.a, [sys.executable, "-m", "hydro_bringup.cli", "record",
                                     "--out", str(out), "--quiet", "--wait", "60"],
                           env[hosts.a.ns], summary)
    if during is not None:
        during(logs / f"{PLANT}.log")
    try:
        code = recorder.wait(timeout=WAIT_S)
    except subprocess.TimeoutExpired:
        code = -1
    return Across(code, summary.read_text(errors="replace"), out, hosts.a.counters(), logs)


def assert_only_the_link(hosts: netns.TwoHosts) -> None:
    """Each host has its loopback and its end of the veth pair, no other interface and no
    route beyond the link's /30: nothing it sends can leave the two namespaces."""
    for host in (hosts.a, hosts.b):
        assert host.interfaces() == sorted([host.device, "lo"])
        routes = host.routes()
        assert [r.split()[0] for r in routes] == [f"{netns.SUBNET}.0/30"], routes


def command_samples(path: Path, te: float) -> np.ndarray:
    """The samples k the bag's commands answer, in the bag's order."""
    te_ns = round(te * 1e9)
    return np.array([sample_time_ns(m) // te_ns
                     for m in bag.read_messages(path, topics=[topics.COMMAND])], dtype=np.int64)


def test_the_namespaces_go_even_when_the_test_fails() -> None:
    with pytest.raises(RuntimeError, match="a failing test"):
        with netns.TwoHosts(tag="f") as made:
            made.spawn(made.a, ["sleep", "60"], os.environ, Path(os.devnull))
            raise RuntimeError("a failing test")
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert made.a.ns not in listed and made.b.ns not in listed
    assert all(p.poll() is not None for p in made.procs)


def test_lockstep_across_two_hosts_equals_the_one_host_run(
        hosts: netns.TwoHosts, tmp_path: Path) -> None:
    one_host = tmp_path / "one_host"
    done = subprocess.run([sys.executable, "-m", "hydro_bringup.cli", "run", str(CONFIG),
                           "--processes", "--duration", str(LOCKSTEP_DURATION), "--quiet",
                           "--out", str(one_host)], capture_output=True, text=True,
                          timeout=WAIT_S)
    assert done.returncode == 0, done.stdout + done.stderr
    across = run_across(hosts, tmp_path, CONFIG, LOCKSTEP_DURATION)
    assert across.returncode == 0, across.explain()
    samples = round(LOCKSTEP_DURATION / 2e-5)
    assert f"samples       {samples} / {samples}" in across.summary, across.explain()
    assert "status        OK" in across.summary, across.explain()
    ours, theirs = load_bag(across.bag), load_bag(one_host)
    assert ours.x.shape == theirs.x.shape == (samples, 3)
    np.testing.assert_array_equal(ours.x.view(np.uint64), theirs.x.view(np.uint64))
    assert ours.u is not None and theirs.u is not None
    np.testing.assert_array_equal(ours.u.view(np.uint64), theirs.u.view(np.uint64))
    # every command came over the link: a datagram at least per sample into host a
    assert across.counters["rx_packets"] >= samples, across.counters
    assert_only_the_link(hosts)


def test_realtime_at_1khz_across_two_hosts(hosts: netns.TwoHosts, tmp_path: Path) -> None:
    config = scenario(tmp_path, Te=REALTIME_TE, timing="realtime")
    across = run_across(hosts, tmp_path, config, REALTIME_DURATION)
    assert across.returncode == 0, across.explain()
    records = read_records(across.bag)
    summary, report = records["summary"], records["reports"][PLANT]
    # the run's own verdict: OK, or DEGRADED for its timing on a bad minute, never a loss
    assert summary["status"] in ("OK", "DEGRADED"), across.explain()
    assert summary["losses"] == {}, across.explain()
    samples = round(REALTIME_DURATION / REALTIME_TE)
    truth = sum(1 for _ in bag.read_messages(across.bag, topics=[topics.TRUTH]))
    assert truth == samples - int(report["overruns"]), across.explain()  # all it published
    assert 0 < int(report["latency_samples"]) <= samples
    assert "latency       command k after measurement k, at the plant: p50 " in across.summary
    assert across.counters["rx_packets"] > 0 and across.counters["tx_packets"] > 0
    assert_only_the_link(hosts)
    print(next(line for line in across.summary.splitlines() if "latency" in line))
    print(f"  status: {summary['status_line']}")


def test_a_pulled_cable_trips_the_watchdog_and_the_loop_recovers(
        hosts: netns.TwoHosts, tmp_path: Path) -> None:
    config = scenario(tmp_path, Te=REALTIME_TE, timing="realtime")

    def pull(plant_log: Path) -> None:
        deadline = time.monotonic() + WAIT_S
        while "started, sample 0" not in netns.read_log(plant_log):
            assert time.monotonic() < deadline, netns.read_log(plant_log)
            time.sleep(0.01)
        time.sleep(PULL_AFTER_S)
        with netns.pulled_cable(hosts):
            time.sleep(PULL_S)

    across = run_across(hosts, tmp_path, config, REALTIME_DURATION, during=pull)
    assert across.returncode == 0, across.explain()
    records = read_records(across.bag)
    summary, report = records["summary"], records["reports"][PLANT]
    trips = watchdog_trips(report)
    # the pull: no command for at least PULL_S, the trip WATCHDOG_TIMEOUT after the last one,
    # and the same controller's command clearing it (a load stall may add other trips)
    pulled = [t for t in trips if t.fed is not None and t.recovered is not None
              and t.recovered - t.fed >= PULL_S / REALTIME_TE - 1]
    assert len(pulled) == 1, across.explain()
    trip = pulled[0]
    assert trip.sender == trip.resumed_by == f"/{CONTROLLER}", trip
    assert trip.fed is not None and abs(trip.trip - trip.fed - WATCHDOG_TIMEOUT / REALTIME_TE) <= 1
    assert all(t.recovered is not None for t in trips), trips  # the loop recovered each time
    # the run's status, summary and bag say it, with how long
    clause = trip.describe(REALTIME_TE)
    assert "lost link" in clause and "applied the fail-safe current" in clause
    assert summary["status"] == "DEGRADED"
    assert clause in summary["status_line"]
    assert f"status        {summary['status_line']}" in across.summary
    assert f"events        {clause}" in across.summary or f"  {clause}" in across.summary
    # the bag: no command from the trip on until the link was back, commands after it
    answered = command_samples(across.bag, REALTIME_TE)
    assert not np.any((answered >= trip.trip) & (answered < trip.trip + 100))
    assert np.any(answered >= trip.recovered)
    assert summary["losses"] == {}, across.explain()  # the plant's own samples all there
    print(f"  status: {summary['status_line']}")
    print(f"  trip: fed {trip.fed}, tripped {trip.trip}, recovered {trip.recovered} "
          f"({(trip.recovered - trip.fed) * REALTIME_TE:.3f} s without a command)")
