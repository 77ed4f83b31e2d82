"""Record the reference bags of bags/reference/ (bags/README.md): short runs of the paper.

Usage (after ``source scripts/env.sh``)::

    python scripts/make_reference_bags.py [--out bags/reference]

Each is what ``hydro run config/<name>.yaml --duration 0.03`` records (the ROS 2 graph in one
process, lockstep: every sample, the nodes' resolved parameters, the config file attached),
then rewritten with zstd-compressed MCAP chunks (what ``ros2 bag record --compression-format
zstd`` would store; records and metadata.yaml unchanged) so that each stays under 400 KiB.
Existing bags of the same names are replaced.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

ROOT = Path(__file__).resolve().parents[1]
DURATION = 0.03  # 1500 samples of Te = 20 us
REFERENCE = ("fig2", "fig4", "fig7")
LIMIT = 400 * 1024


def compress(source: Path, target: Path) -> None:
    """Copy the MCAP file ``source`` to ``target`` record for record, zstd-compressed."""
    with source.open("rb") as inp, target.open("wb") as out:
        reader = make_reader(inp)
        header, summary = reader.get_header(), reader.get_summary()
        assert summary is not None
        writer = Writer(out, compression=CompressionType.ZSTD)
        writer.start(profile=header.profile, library=header.library)
        schemas = {sid: writer.register_schema(s.name, s.encoding, s.data)
                   for sid, s in summary.schemas.items()}
        channels = {cid: writer.register_channel(c.topic, c.message_encoding,
                                                 schemas.get(c.schema_id, 0), c.metadata)
                    for cid, c in summary.channels.items()}
        for _, channel, message in reader.iter_messages(log_time_order=False):
            writer.add_message(channels[channel.id], message.log_time, message.data,
                               message.publish_time, message.sequence)
        for attachment in reader.iter_attachments():
            writer.add_attachment(attachment.create_time, attachment.log_time, attachment.name,
                                  attachment.media_type, attachment.data)
        for record in reader.iter_metadata():
            writer.add_metadata(record.name, record.metadata)
        writer.finish()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "bags" / "reference")
    args = parser.parse_args()
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    os.chdir(ROOT)  # the bags store the config path relative to the repository
    from hydro_bringup.running.graph import run_graph

    for name in REFERENCE:
        target = out / name
        with tempfile.TemporaryDirectory(prefix="hydro-reference-") as tmp:
            recorded = Path(tmp) / name
            result = run_graph(f"config/{name}.yaml", recorded, duration=DURATION)
            if not result.ok:
                print(f"{name}: the run failed: {result.error}", file=sys.stderr)
                return 1
            if target.exists():
                shutil.rmtree(target)
            target.mkdir()
            for path in recorded.iterdir():
                if path.suffix == ".mcap":
                    compress(path, target / path.name)
                else:
                    shutil.copy(path, target / path.name)
        size = sum(p.stat().st_size for p in target.iterdir())
        print(f"{target}: {result.completed} samples, {size / 1024:.0f} KiB")
        if size > LIMIT:
            print(f"{target}: over {LIMIT // 1024} KiB", file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
