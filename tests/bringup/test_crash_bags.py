"""A bag survives a crash: after SIGKILL of `hydro run` mid-run (one process and processes),
rosbags, the mcap reader and mcap_ros2 open the bag as it is, each with the message counts of
its metadata.yaml; a file torn inside a chunk names `hydro repair`, which makes it open."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from hydro_bringup import cli
from hydro_bringup.analysis.bagdata import DataError, load_bag
from hydro_bringup.running.shm import remove_orphans, shm_entries
from hydro_msgs_py import bag, convert, qos, topics

from support.bags import chunk_indexes, metadata_counts, reader_counts

CONFIG = Path(__file__).resolve().parents[2] / "config" / "fig7.yaml"
READERS = ("rosbags", "mcap", "mcap_ros2")


def _children(pid: int) -> list[int]:
    try:
        tasks = Path(f"/proc/{pid}/task").iterdir()
        return [int(c) for t in tasks for c in (t / "children").read_text().split()]
    except OSError:
        return []


def _listed(out: Path) -> list[str]:
    info = yaml.safe_load((out / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return list(info["relative_file_paths"])


def _truth_on_disk(out: Path, files: int = 1) -> int:
    try:
        return metadata_counts(out).get(topics.TRUTH, 0) if len(_listed(out)) >= files else 0
    except (OSError, yaml.YAMLError, TypeError, KeyError):
        return 0


@pytest.mark.parametrize(("processes", "bag_args"), [
    (False, ["--compression", "zstd"]), (True, ["--compression", "zstd"]),
    (False, ["--compression", "none"]),
    (False, ["--compression", "zstd", "--max-bag-size", "60000"]),
], ids=["one_process_zstd", "processes_zstd", "one_process_none", "one_process_split_zstd"])
def test_a_killed_run_leaves_a_bag_that_every_reader_opens_as_metadata_says(
    processes: bool, bag_args: list[str], tmp_path: Path
) -> None:
    out = tmp_path / "run"
    before = shm_entries()
    args = [sys.executable, "-m", "hydro_bringup.cli", "run", str(CONFIG), "--out", str(out),
            "--duration", "0.5", "--quiet", *(["--processes"] if processes else []), *bag_args]
    child = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
    nodes: list[int] = []
    try:
        deadline = time.monotonic() + 120
        files = 2 if "--max-bag-size" in bag_args else 1
        while (_truth_on_disk(out, files) == 0 and child.poll() is None
               and time.monotonic() < deadline):
            nodes = _children(child.pid) or nodes
            time.sleep(0.05)  # polls the bag on disk; the run owes us no signal
        assert child.poll() is None, "the run ended before its first chunk reached the disk"
        assert _truth_on_disk(out, files) > 0
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    deadline = time.monotonic() + 30
    while any(Path(f"/proc/{pid}").exists() for pid in nodes) and time.monotonic() < deadline:
        time.sleep(0.05)  # the nodes stop on their parent's death (PR_SET_PDEATHSIG)
    # none is left behind: one orphan once spun for good in a Fast DDS teardown deadlock
    # (hydro_node_common.main.TEARDOWN_S bounds it)
    assert not [pid for pid in nodes if Path(f"/proc/{pid}").exists()]
    claimed = metadata_counts(out)
    assert claimed.get(topics.TRUTH, 0) > 0
    if "--max-bag-size" in bag_args:  # killed once the bag had been split
        assert len(_listed(out)) > 1
    assert reader_counts(out) == dict.fromkeys(READERS, claimed)
    ks = [convert.sample_index(m.message.header.stamp, 20_000)
          for m in bag.read_messages(out, [topics.TRUTH])]
    assert ks == list(range(len(ks)))  # complete from sample 0, no hole
    assert load_bag(out).status.startswith("FAILED: the run did not end")  # hydro report's
    # a SIGKILLed runner cannot remove its own Fast DDS files; nothing of it is alive now
    remove_orphans(before)


def test_a_torn_bag_names_hydro_repair_and_opens_after_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    with bag.BagWriter(out, chunk_size=4096) as writer:
        writer.add_topic(topics.COMMAND, topics.MESSAGE_TYPES[topics.COMMAND],
                         [qos.qos_for(topics.COMMAND, qos.LOCKSTEP)])
        for k in range(2000):
            writer.write(topics.COMMAND, bag.serialize(convert.command_msg(k, 20_000, k / 8)),
                         k * 20_000)
    path = out / "run_0.mcap"
    chunks = chunk_indexes(path)
    assert len(chunks) > 4
    torn = chunks[3]
    os.truncate(path, torn.chunk_start_offset + torn.chunk_length // 2)  # killed mid-write

    with pytest.raises(bag.BagError, match=f"run `hydro repair {out}`"):
        list(bag.read_messages(out))
    with pytest.raises(DataError, match=f"run `hydro repair {out}`"):  # hydro report's
        load_bag(out)
    assert cli.main(["repair", str(out)]) == cli.EXIT_OK
    claimed = metadata_counts(out)
    assert claimed == {topics.COMMAND: chunks[2].message_end_time // 20_000 + 1}  # 3 chunks
    assert f"holds {claimed[topics.COMMAND]} messages" in capsys.readouterr().out
    assert reader_counts(out) == dict.fromkeys(READERS, claimed)


def test_hydro_repair_of_a_missing_bag_says_so_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli.main(["repair", str(tmp_path / "none")]) == cli.EXIT_USAGE
    err = capsys.readouterr().err.strip()
    assert err.startswith("hydro: repair: ") and "\n" not in err


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_a_composed_realtime_run_signalled_as_a_group_closes_its_bag_without_a_traceback(
    sig: signal.Signals, tmp_path: Path
) -> None:
    """Ctrl-C (or a service manager's SIGTERM) reaches the whole process group, the composed
    realtime rig's bag process included: it ignores it, and the loop's process stops the run
    and has it close the bag."""
    out = tmp_path / "run"
    child = subprocess.Popen(
        [sys.executable, "-m", "hydro_bringup.cli", "run", str(CONFIG), "--composed", "--mode",
         "realtime", "--duration", "10", "--out", str(out), "--quiet"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        while _truth_on_disk(out) == 0 and child.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)  # polls the bag on disk; the run owes us no signal
        assert child.poll() is None, "the run ended before its first chunk reached the disk"
        os.killpg(child.pid, sig)
        output, _ = child.communicate(timeout=120)
    finally:
        if child.poll() is None:
            os.killpg(child.pid, signal.SIGKILL)
            child.wait()
    assert "Traceback" not in output and "Error" not in output, output
    assert child.returncode == cli.EXIT_OK, output
    assert "INTERRUPTED" in output, output
    claimed = metadata_counts(out)
    assert claimed.get(topics.TRUTH, 0) > 0
    assert reader_counts(out) == dict.fromkeys(READERS, claimed)
    bag.verify_bag(out)
    assert load_bag(out).status.startswith("INTERRUPTED")  # closed: its summary is in it
