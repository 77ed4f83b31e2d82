"""A bag that is not what was written is never read as if it were: one flipped bit in any chunk,
in a record outside the chunks or in the summary makes `hydro report`, `hydro replay` and
`hydro run --from-bag` refuse it in one line naming the damage; `hydro repair` keeps every
intact chunk, names the bad ones, and counts exactly what it kept. A full disk while recording
(a small tmpfs as --out) ends each layout's run FAILED in one line, with a bag consistent up
to its last complete chunk and no temporary file left (bags/README.md, "Integrity" and "A full
disk")."""

from __future__ import annotations

import shutil
import struct
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from mcap.opcode import Opcode
from mcap.records import Message

from hydro_bringup import cli
from hydro_bringup.analysis import engine_runs, replay, report
from hydro_bringup.closed_loop.engine import simulate
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_msgs_py import bag
from hydro_msgs_py.bag.integrity import Scan, walk

from support.bags import metadata_counts, reader_counts

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "config" / "fig7.yaml"
READERS = ("rosbags", "mcap", "mcap_ros2")


@dataclass(frozen=True)
class Record:
    """A top-level record of the file: its opcode, where its body starts and how long it is."""

    opcode: int
    body: int
    length: int


def _records(path: Path) -> list[Record]:
    data = path.read_bytes()
    out, offset = [], 8
    while offset < len(data) - 8:
        opcode, length = struct.unpack_from("<BQ", data, offset)
        out.append(Record(opcode, offset + 9, length))
        offset += 9 + length
    return out


def _messages_per_chunk(path: Path) -> list[int]:
    """How many messages each chunk holds, in file order (the intact file)."""
    per_offset: dict[int, int] = {}
    with path.open("rb") as stream:
        for offset, record in walk(stream, Scan(size=path.stat().st_size)):
            if isinstance(record, Message):
                per_offset[offset] = per_offset.get(offset, 0) + 1
    return [per_offset[o] for o in sorted(per_offset)]


@pytest.fixture(scope="module")
def intact(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A rig bag (an engine run written as the graph records it) of several chunks."""
    scenario = Scenario.from_file(CONFIG, 0.08)
    path = tmp_path_factory.mktemp("intact") / "run"
    engine_runs.write_engine_bag(path, scenario, simulate(scenario), CONFIG)
    chunks = [r for r in _records(path / "run_0.mcap") if r.opcode == Opcode.CHUNK]
    assert len(chunks) >= 4
    return path


def _flip(intact: Path, tmp: Path, where: str) -> tuple[Path, int | None]:
    """A copy of the bag with one bit flipped in the middle of ``where``'s body: 'chunk N'
    (1-based), 'metadata' (the first metadata record) or 'summary' (the chunk indexes);
    the chunk's number where it is one."""
    target = tmp / "bag"
    shutil.copytree(intact, target)
    path = target / "run_0.mcap"
    records = _records(path)
    number = None
    if where.startswith("chunk"):
        number = int(where.split()[1])
        record = [r for r in records if r.opcode == Opcode.CHUNK][number - 1]
    elif where == "metadata":
        record = next(r for r in records if r.opcode == Opcode.METADATA)
    else:
        record = next(r for r in records if r.opcode == Opcode.CHUNK_INDEX)
    data = bytearray(path.read_bytes())
    data[record.body + record.length // 2] ^= 0x04
    path.write_bytes(bytes(data))
    return target, number


PLACES = ["chunk 1", "chunk 2", "chunk 3", "chunk 4", "last chunk", "metadata", "summary"]


def _place(where: str, intact: Path) -> str:
    if where == "last chunk":
        chunks = [r for r in _records(intact / "run_0.mcap") if r.opcode == Opcode.CHUNK]
        return f"chunk {len(chunks)}"
    return where


def _one_line(err: str, prefix: str) -> str:
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(prefix), lines[0]
    assert "Traceback" not in err
    return lines[0]


@pytest.mark.parametrize("where", PLACES)
def test_report_replay_and_rerun_refuse_a_flipped_bit_in_one_line(
    where: str, intact: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    damaged, number = _flip(intact, tmp_path, _place(where, intact))
    named = f"chunk {number} " if number is not None else (
        "outside every chunk" if where == "metadata" else "summary section")
    for argv, module, prefix in (
        ([str(damaged), "--out", str(tmp_path / "r")], report, "hydro report: error: "),
        ([str(damaged)], replay, "hydro replay: error: "),
        (["run", "--from-bag", str(damaged), "--out", str(tmp_path / "rerun")], cli,
         "hydro: --from-bag "),
    ):
        rc = module.main(argv)
        line = _one_line(capsys.readouterr().err, prefix)
        assert rc == 2, line
        assert "corrupt bag" in line and named in line, line
    assert not (tmp_path / "r" / "report.md").exists()
    assert not (tmp_path / "rerun").exists()


@pytest.mark.parametrize("where", PLACES)
def test_repair_keeps_every_intact_chunk_and_names_the_bad_one(
    where: str, intact: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    per_chunk = _messages_per_chunk(intact / "run_0.mcap")
    damaged, number = _flip(intact, tmp_path, _place(where, intact))
    kept = sum(per_chunk) - (per_chunk[number - 1] if number is not None else 0)
    assert cli.main(["repair", str(damaged)]) == cli.EXIT_OK
    line = _one_line(capsys.readouterr().out, "hydro repair: ")
    assert f"holds {kept} messages" in line, line
    if number is not None:
        assert f"chunk {number} (" in line and "CRC mismatch" in line, line
    claimed = metadata_counts(damaged)
    assert sum(claimed.values()) == kept  # never below what is intact on disk
    assert reader_counts(damaged) == dict.fromkeys(READERS, claimed)
    bag.verify_bag(damaged)  # what repair wrote is intact
    assert sorted(p.name for p in damaged.iterdir()) == ["metadata.yaml", "run_0.mcap"]


# --- a full disk -------------------------------------------------------------------------------


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 3 MB tmpfs (mount needs root: skipped with the reason otherwise)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mount)],
                          capture_output=True, text=True, check=False)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs for a full disk: {done.stderr.strip() or 'mount'}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=False)


_NONE = ["--compression", "none"]  # the disk is sized for uncompressed chunks
LAYOUTS = {
    "one_process": ["--duration", "2", *_NONE],
    "processes": ["--duration", "2", "--processes", *_NONE],
    "graph_realtime": ["--duration", "30", "--mode", "realtime", "-p", "Te:=0.001", *_NONE],
    "composed": ["--duration", "2", "--composed", *_NONE],
    "composed_zstd": ["--duration", "2", "--composed", "--compression", "zstd"],
    "composed_realtime": ["--duration", "2", "--composed", "--mode", "realtime", *_NONE],
}


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_a_full_disk_ends_the_run_failed_with_a_consistent_bag(
    layout: str, small_disk: Path
) -> None:
    out = small_disk / "run"
    done = subprocess.run([sys.executable, "-m", "hydro_bringup.cli", "run", str(CONFIG),
                           "--out", str(out), "--quiet", *LAYOUTS[layout]],
                          capture_output=True, text=True, timeout=600, check=False)
    output = done.stdout + done.stderr
    assert "Traceback" not in output, output
    assert done.returncode == cli.EXIT_FAILED, output
    named = [line for line in output.splitlines() if "No space left on device" in line]
    assert len(named) == 1, output
    assert named[0].strip().startswith("status        FAILED: the bag could not be written"), \
        named[0]
    assert sorted(p.name for p in out.iterdir()) == ["metadata.yaml", "run_0.mcap"]  # no .tmp
    claimed = metadata_counts(out)
    assert sum(claimed.values()) > 0
    assert f"holds the {sum(claimed.values())} messages" in named[0]
    assert reader_counts(out) == dict.fromkeys(READERS, claimed)
    bag.verify_bag(out)
