"""Link each package's setup.py data_files into an install prefix, as colcon --symlink-install does.

setuptools' editable installs (PEP 660) do not install ``data_files``, so after
``pip install -e hydro_plant`` the venv has no ``share/ament_index/resource_index/packages/
hydro_plant`` marker and ``ament_index_python.get_package_share_directory('hydro_plant')``
fails.  scripts/setup.sh runs this after the editable install::

    python scripts/link_data_files.py --prefix .venv hydro_msgs_py hydro_plant ...

Each file listed in a package's ``data_files`` becomes a symlink
``<prefix>/<dir>/<name> -> <package>/<file>``; an existing file or link there is replaced.
"""

from __future__ import annotations

import argparse
import os
import runpy
import sys
from pathlib import Path
from typing import Any
from unittest import mock


def data_files(package_dir: Path) -> list[tuple[str, list[str]]]:
    """The ``data_files`` argument that ``package_dir/setup.py`` passes to setup()."""
    captured: dict[str, Any] = {}
    cwd = Path.cwd()
    os.chdir(package_dir)
    try:
        with mock.patch("setuptools.setup", side_effect=lambda **kw: captured.update(kw)):
            runpy.run_path("setup.py", run_name="__main__")
    finally:
        os.chdir(cwd)
    return [(str(dest), [str(f) for f in files]) for dest, files in captured.get("data_files", [])]


def link(package_dir: Path, prefix: Path) -> list[Path]:
    made: list[Path] = []
    for dest, files in data_files(package_dir):
        for name in files:
            source = (package_dir / name).resolve()
            target = prefix / dest / Path(name).name
            target.parent.mkdir(parents=True, exist_ok=True)
            if target.is_symlink() or target.exists():
                target.unlink()
            target.symlink_to(source)
            made.append(target)
    return made


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--prefix", type=Path, required=True)
    parser.add_argument("packages", nargs="+", type=Path, help="package folders (with setup.py)")
    args = parser.parse_args(argv)
    for package_dir in args.packages:
        made = link(package_dir.resolve(), args.prefix.resolve())
        print(f"link_data_files: {package_dir}: {len(made)} files linked into {args.prefix}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
