"""The test law plugins (tests/bringup/law_plugins) installed without pip: a .dist-info with
their entry points (group hydro_rig.laws) in a folder put on sys.path and PYTHONPATH, so
that closed_loop.plugins finds them through importlib.metadata as any installed plugin."""

from __future__ import annotations

import os
import shutil
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

SOURCE = Path(__file__).resolve().parents[1] / "bringup" / "law_plugins" / "hydro_test_laws.py"
ENTRY_POINTS = {"pd_test": "PdLaw", "pd_test_compiled": "PdLawCompiled",
                "slow_test": "SlowLaw", "broken_test": "BrokenLaw", "not_a_law": "NotALaw",
                "missing_module": None}


@contextmanager
def installed_laws(folder: Path) -> Iterator[Path]:
    """The test laws installed in ``folder`` for the duration (sys.path and PYTHONPATH)."""
    folder.mkdir(parents=True, exist_ok=True)
    shutil.copy(SOURCE, folder / SOURCE.name)
    info = folder / "hydro_test_laws-0.0.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: hydro-test-laws\n"
                                   "Version: 0.0\n")
    lines = [f"{name} = {'hydro_test_laws:' + obj if obj else 'no_such_module:Law'}"
             for name, obj in ENTRY_POINTS.items()]
    (info / "entry_points.txt").write_text("[hydro_rig.laws]\n" + "\n".join(lines) + "\n")
    old_path = os.environ.get("PYTHONPATH")
    sys.path.insert(0, str(folder))
    os.environ["PYTHONPATH"] = os.pathsep.join([str(folder), *filter(None, [old_path])])
    try:
        yield folder
    finally:
        sys.path.remove(str(folder))
        sys.modules.pop("hydro_test_laws", None)
        if old_path is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = old_path
