"""`hydro run --from-bag BAG`: a bag alone is enough to run it again (:func:`rerun_config`);
docs/design.md, "The data's way".
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hydro_msgs_py.bag import BagError
from hydro_msgs_py.bag.run_records import read_run_records
from hydro_msgs_py.scenario import dump_params_file

# Set by the runner itself for every run (start-up gate) or by rclpy, not by the scenario.
RUNNER_OWNED = ("expected_subscribers.", "use_sim_time", "start_type_description_service")


@dataclass(frozen=True)
class RecordedRun:
    """What a bag says about how it was made."""

    config: Path  # the parameter file written from the bag
    timing: str
    processes: bool
    duration: float
    composed: bool = False  # hydro run --composed
    paired: bool = False  # hydro run --processes --paired


def rerun_config(bag: Path, dest: Path) -> RecordedRun:
    """Write the recorded run's parameters to the parameter file `dest`; return its settings.

    The graph runner stores each node's resolved parameters in the bag (MCAP metadata records
    'parameters/<node>', values JSON-encoded) and the run's settings ('hydro_run'); the file
    gets one section per node, so the rerun starts from exactly the parameters the recorded run
    had, ``-p`` overrides included.

    Raises:
        BagError: the bag holds no recorded parameters or run settings (not a bag written by
            hydro run).
    """
    records = read_run_records(bag)
    if "parameters" not in records or "run" not in records:
        raise BagError(f"{bag}: no recorded parameters (not a bag written by hydro run)")
    per_node: dict[str, dict[str, Any]] = {}
    for node, values in records["parameters"].items():
        per_node[node] = {key: value for key, value in values.items()
                          if not key.startswith(RUNNER_OWNED)}
    dest.parent.mkdir(parents=True, exist_ok=True)
    dump_params_file(per_node, dest)
    run = records["run"]
    return RecordedRun(config=dest, timing=run["timing"], processes=run["processes"],
                       duration=run["duration"], composed=run.get("composed", False),
                       paired=run.get("paired", False))
