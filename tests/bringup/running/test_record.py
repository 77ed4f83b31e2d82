"""``hydro record`` beside a rig started by hand: the three nodes from their console scripts (as
``ros2 run`` starts them), the way the launch file's record:=true starts them (the recorder
counted among the subscribers, the plant holding sample 0 until the recorder releases it).

The bag holds every sample of every reliable rig topic (/clock is best effort by design), the
nodes' resolved parameters and the bag layout `hydro run` writes: its report equals the
report of `hydro run` for the same scenario and duration, figure for figure.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import signal
import struct
import subprocess
import sys
import termios
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from hydro_bringup.analysis import replay
from hydro_bringup.analysis.bagdata import load_bag, read_run_config
from hydro_bringup.analysis.report import run_summary
from hydro_bringup.running.record_command import recording_overrides
from hydro_msgs_py import bag, topics
from hydro_msgs_py.scenario import dump_params_file, load_params_file, under_namespace

ROOT = Path(__file__).resolve().parents[3]
CONFIG = ROOT / "config" / "fig7.yaml"
DURATION = 0.004  # 200 samples of Te = 20 us
SAMPLES = 200
EXES = {"hydro_plant": "hydro_plant_node", "hydro_observer": "hydro_observer_node",
        "hydro_controller": "hydro_controller_node"}
RECORDED = (topics.POSITION, topics.TRUTH, topics.ESTIMATE, topics.COMMAND)
# what differs between a `hydro run` and a `hydro record` of one scenario: where it came from
PROVENANCE = ("run", "source", "config_origin", "notes")


def _hydro(*args: str) -> list[str]:
    return [sys.executable, "-m", "hydro_bringup.cli", *args]


def _stop(children: list[subprocess.Popen[bytes]]) -> None:
    for child in children:
        if child.poll() is None:
            child.send_signal(signal.SIGINT)
    for child in children:
        try:
            child.wait(timeout=20)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def _start_rig(tmp: Path, namespace: str, duration: float) -> list[subprocess.Popen[bytes]]:
    """The three nodes from their console scripts, as the launch file's record:=true starts
    them, under ``namespace`` (the file's node sections moved there, as ros2 wants them)."""
    config = tmp / CONFIG.name
    dump_params_file(under_namespace(load_params_file(CONFIG), namespace) if namespace
                     else load_params_file(CONFIG), config)
    children = []
    for name, params in recording_overrides(CONFIG, duration).items():
        overrides = tmp / f"overrides_{name}.yaml"
        dump_params_file({f"{namespace}/{name}": params}, overrides)
        with (tmp / f"{name}.log").open("wb") as log:
            children.append(subprocess.Popen(
                [str(Path(sys.prefix) / "bin" / EXES[name]), "--ros-args", "--params-file",
                 str(config), "--params-file", str(overrides), "--log-level", "warn",
                 *topics.namespace_arguments(namespace)],
                stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT))
    return children


@dataclass(frozen=True)
class Recorded:
    namespace: str
    run_bag: Path  # `hydro run` of the scenario
    record_bag: Path  # `hydro record` of the same scenario started by hand
    stdout: str  # hydro record's summary


@pytest.fixture(scope="module", params=["", "/rig1"])
def recorded(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
             ) -> Recorded:
    namespace = request.param
    tmp = tmp_path_factory.mktemp("record")
    run_bag, record_bag = tmp / "run", tmp / "record"
    done = subprocess.run(_hydro("run", str(CONFIG), "--out", str(run_bag), "--quiet",
                                 "--duration", str(DURATION), "--namespace", namespace),
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stdout + done.stderr
    children: list[subprocess.Popen[bytes]] = []
    try:
        children = _start_rig(tmp, namespace, DURATION)
        rec = subprocess.run(_hydro("record", "--out", str(record_bag), "--quiet",
                                    "--namespace", namespace),
                             capture_output=True, text=True, timeout=180)
        assert rec.returncode == 0, rec.stdout + rec.stderr
        assert children[0].wait(timeout=30) == 0  # the plant ends with its duration
    finally:
        _stop(children)
    return Recorded(namespace, run_bag, record_bag, rec.stdout)


def test_every_sample_of_every_rig_topic_is_in_the_bag(recorded: Recorded) -> None:
    stdout = recorded.stdout
    assert f"samples       {SAMPLES} / {SAMPLES}" in stdout
    assert "status        OK" in stdout
    assert stdout.startswith("hydro record: ")
    names = [topics.namespaced(t, recorded.namespace) for t in RECORDED]
    stamps: dict[str, list[int]] = {t: [] for t in names}
    for m in bag.read_messages(recorded.record_bag, topics=names):
        stamps[m.topic].append(m.log_time_ns)
    for topic in names:
        assert len(stamps[topic]) == SAMPLES, topic
        assert len(set(stamps[topic])) == SAMPLES, topic  # each sample once


def test_the_bag_holds_each_nodes_resolved_parameters(recorded: Recorded) -> None:
    record_bag = recorded.record_bag
    records = bag.read_metadata(record_bag)
    for name in EXES:
        assert f"parameters/{name}" in records
    assert records["hydro_run"]["recorded_by"] == "hydro record"
    config = read_run_config(record_bag)
    assert config.known
    assert "resolved parameters" in config.origin


def test_the_report_equals_that_of_hydro_run(recorded: Recorded) -> None:
    of_run, of_record = (run_summary(load_bag(b)) for b in (recorded.run_bag,
                                                              recorded.record_bag))
    for key in PROVENANCE:
        of_run.pop(key), of_record.pop(key)
    assert of_record == of_run
    assert of_record["samples"] == SAMPLES and of_record["missing_samples"] == of_run[
        "missing_samples"]


def test_no_rig_then_ctrl_c_records_nothing(tmp_path: Path) -> None:
    """Waiting for a rig that is not there, Ctrl-C ends `hydro record` cleanly: exit 0, no bag."""
    child = subprocess.Popen(_hydro("record", "--out", str(tmp_path / "b"), "--namespace",
                                    "/nobody_here"),
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        with pytest.raises(subprocess.TimeoutExpired):
            child.wait(timeout=3)
        child.send_signal(signal.SIGINT)
        out, err = child.communicate(timeout=30)
    finally:
        _stop([child])  # type: ignore[list-item]
    assert child.returncode == 0, err
    assert "nothing recorded" in err
    assert not (tmp_path / "b").exists()


def test_replay_redrives_its_bag_bit_for_bit(recorded: Recorded, tmp_path: Path) -> None:
    """`hydro replay --redrive` takes the bag: the cores, run offline on its measurements,
    give its estimates and commands bit for bit."""
    result = replay.redrive(recorded.record_bag, CONFIG, tmp_path / "out")
    assert result.warnings == ()
    old, new = load_bag(recorded.record_bag), load_bag(tmp_path / "out")
    assert old.z_hat is not None and new.z_hat is not None and new.u_redrive is not None
    np.testing.assert_array_equal(new.z_hat.view(np.uint64), old.z_hat.view(np.uint64))
    np.testing.assert_array_equal(new.u_redrive.view(np.uint64), old.u.view(np.uint64))


def test_ctrl_c_closes_the_bag_with_what_was_recorded(tmp_path: Path) -> None:
    """SIGINT while it records: exit 0, the summary says INTERRUPTED, the bag is closed and
    holds what came. (stderr a pseudo-terminal, where the progress bar tells how far it is.)"""
    out = tmp_path / "bag"
    children = _start_rig(tmp_path, "", 0.5)
    terminal, stderr = os.openpty()
    fcntl.ioctl(stderr, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
    try:
        child = subprocess.Popen(_hydro("record", "--out", str(out)), stdout=subprocess.PIPE,
                                 stderr=stderr, text=True)
        os.close(stderr)
        seen, deadline = "", time.monotonic() + 60
        try:
            while _progress(seen) < 0.002 and time.monotonic() < deadline:  # 100 samples in
                seen += os.read(terminal, 4096).decode(errors="replace")
        except OSError:  # the terminal closed: hydro record ended before the signal
            out_text, _ = child.communicate(timeout=60)
            raise AssertionError(f"hydro record ended early:\n{seen[-2000:]}\n{out_text}"
                                 ) from None
        child.send_signal(signal.SIGINT)
        while True:  # drain the terminal, so that the child never blocks on it
            try:
                if not os.read(terminal, 4096):
                    break
            except OSError:
                break
        stdout, _ = child.communicate(timeout=60)
    finally:
        _stop(children)
        os.close(terminal)
    assert child.returncode == 0, stdout
    assert "INTERRUPTED at sample" in stdout
    assert bag.read_metadata(out)["hydro_summary"]["interrupted"] == "true"
    recorded = sum(1 for _ in bag.read_messages(out, [topics.TRUTH]))
    assert 100 <= recorded < 25000


def _progress(stderr: str) -> float:
    """The simulated time the last progress bar shows, 0 before the first."""
    times = re.findall(r"t=([0-9.]+)/", stderr)
    return float(times[-1]) if times else 0.0


# --- every start order ends with a true statement, in bounded time -----------------------

ORDER_DURATION = 0.004
PLAIN = ROOT / "tests" / "bringup" / "fixtures" / "plain_controller.py"
HINT = "start it with start.hold:=true"


def _node(tmp: Path, name: str, *args: str, hold: bool = False,
          extra: tuple[str, ...] = ()) -> subprocess.Popen[bytes]:
    """One rig node by hand, from the scenario's file and nothing else (no recorder counted)."""
    command = [str(Path(sys.prefix) / "bin" / EXES[name])] if name in EXES else [
        sys.executable, str(PLAIN), *args]
    with (tmp / f"{name}.log").open("ab") as log:
        return subprocess.Popen(
            [*command, "--ros-args", "--params-file", str(CONFIG), "-p",
             f"duration:={ORDER_DURATION}", *(["-p", "start.hold:=true"] if hold else []),
             *extra, "--log-level", "warn"],
            stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT)


def _record(out: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(_hydro("record", "--out", str(out), "--quiet", "--wait", "20",
                                   *args),
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


ORDERS = {
    # order: the steps, in turn ("record", a node's name, "+hold": held; "wait": the plant ends)
    "recorder first, plant held": ("record", "hydro_plant+hold", "hydro_observer",
                                   "hydro_controller"),
    "recorder first, no hold": ("record", "hydro_plant", "hydro_observer", "hydro_controller"),
    "plant first": ("hydro_plant", "record", "hydro_observer", "hydro_controller"),
    "nodes first, then the recorder": ("hydro_plant", "hydro_observer", "hydro_controller",
                                       "wait", "record"),
}


@pytest.mark.parametrize("order", list(ORDERS))
def test_every_start_order_ends_with_a_true_statement(order: str, tmp_path: Path) -> None:
    """Whatever the order the nodes and `hydro record` start in, it exits in bounded time and
    its last word is true: OK with every sample in the bag, or what the bag lacks and why (the
    plant ran before the recorder joined: start.hold), or no rig and why; a held plant is
    recorded complete."""
    out = tmp_path / "bag"
    children: list[subprocess.Popen[bytes]] = []
    rec: subprocess.Popen[str] | None = None
    try:
        for step in ORDERS[order]:
            if step == "record":
                rec = _record(out)
                time.sleep(2)  # it is waiting for the rig
            elif step == "wait":
                assert children[0].wait(timeout=60) == 0  # the plant ran its duration
            else:
                name = step.removesuffix("+hold")
                children.append(_node(tmp_path, name, hold=step.endswith("+hold")))
        assert rec is not None
        stdout, stderr = rec.communicate(timeout=150)  # bounded: never a hang
    finally:
        _stop(children + ([rec] if rec is not None else []))  # type: ignore[list-item]
    said = stdout + stderr
    if "no complete rig" in stderr:  # the plant had ended before the recorder saw it: a
        # plant not held runs its 200 samples as soon as its own subscribers match, which may
        # be before the recorder's discovery shows it, whoever started first
        assert rec.returncode == 1 and HINT in stderr and not out.exists(), said
        assert "+hold" not in "".join(ORDERS[order]), said
        return
    summary = bag.read_metadata(out)["hydro_summary"]
    truth = {m.log_time_ns for m in bag.read_messages(out, [topics.TRUTH])}
    if "status        OK" in stdout:
        assert rec.returncode == 0 and len(truth) == SAMPLES, said
        assert f"samples       {SAMPLES} / {SAMPLES}" in stdout and "none missing" in stdout
    else:
        assert order != "recorder first, plant held", said
        assert rec.returncode == 1 and HINT in stdout, said
        assert "the plant ran before the recorder joined" in summary["status_line"]
        lost = json_losses(summary)
        assert lost[topics.TRUTH] == SAMPLES - len(truth) > 0, said  # what it says it lacks
        assert f"{sum(lost.values())} samples missing" in stdout, said


def json_losses(summary: dict[str, str]) -> dict[str, int]:
    """The bag summary's losses, topic -> samples lost."""
    return {str(k): int(v) for k, v in json.loads(summary["losses"]).items()}


# --- whatever controllers are in the rig, by what they do, their parameters included ------

CONTROLLER_RIGS = {
    # rig: (the controller nodes, extra ROS arguments of every node)
    "ours active, a plain managed node beside it": (("hydro_controller", "plain_standby"), ()),
    "only a plain managed node, commanding": (("plain_active",), ("-p", "timing:=realtime")),
}


@pytest.mark.parametrize("rig", list(CONTROLLER_RIGS))
def test_every_controller_in_the_rig_is_recorded(rig: str, tmp_path: Path) -> None:
    """`hydro record` assumes no controller's name: a plain rclpy managed node (written in the
    tests against the standard contract) is found by what it does, its parameters and
    commands are in the bag; the paper's gain conditions are printed only beside a
    controller of ours."""
    names, extra = CONTROLLER_RIGS[rig]
    out = tmp_path / "bag"
    children = []
    try:
        for name in names:  # the plain node first: it answers ROS a moment after ours
            activate = ["--activate"] if name == "plain_active" else []
            children.append(_node(tmp_path, name, *activate, extra=extra))
        children += [_node(tmp_path, "hydro_plant", hold=True, extra=extra),
                     _node(tmp_path, "hydro_observer", extra=extra)]
        rec = _record(out)
        stdout, stderr = rec.communicate(timeout=150)
    finally:
        _stop(children)
    assert out.exists(), stdout + stderr
    records = bag.read_metadata(out)
    assert "parameters/plain_controller" in records, stdout + stderr
    assert json.loads(records["parameters/plain_controller"]["gain"]) == 0.05
    conditions = "of the paper's gain conditions" in stdout or "VIOLATED" in stdout
    if "hydro_controller" in names:
        assert "parameters/hydro_controller" in records and conditions, stdout
        assert "status        OK" in stdout, stdout + stderr
    else:
        assert "parameters/hydro_controller" not in records and not conditions, stdout
        senders = {m.message.header.frame_id
                   for m in bag.read_messages(out, [topics.COMMAND])}
        assert senders == {"/plain_controller"}, senders
