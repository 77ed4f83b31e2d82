"""``hydro evaluate``: a law plugin and the paper's four laws through the battery; the scorecard
as Markdown, JSON and plots in one directory (docs/controllers.md, Judging a controller)."""

from __future__ import annotations

import argparse
import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

from hydro_bringup.cli_support import (
    EXIT_FAILED,
    EXIT_OK,
    Subcommand,
    describe,
    positive_float,
    usage_error,
)

BASE = Path("fig7")


def _arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("law", nargs="?", default=None,
                        help="the law plugin to judge (an entry point of group hydro_rig.laws, "
                        "e.g. pi_servo); none: the paper's four laws alone")
    parser.add_argument("--params", type=Path, default=None, metavar="FILE",
                        help="a parameter file with the plugin's section (its node's name)")
    parser.add_argument("--out", type=Path, default=Path("scorecard"),
                        help="directory for scorecard.md, scorecard.json and the plots "
                        "(default ./scorecard)")
    parser.add_argument("--case", action="append", default=[], metavar="NAME",
                        help="run only this case (repeatable; default: the whole battery)")
    parser.add_argument("--duration", type=positive_float, default=0.5,
                        help="simulated seconds per case (default 0.5)")
    parser.add_argument("--no-paper", action="store_true",
                        help="the plugin alone, without the paper's four laws beside it")
    parser.add_argument("--no-plots", action="store_true", help="no PNG plots")


def _json_safe(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_safe(v) for v in value]
    return value


def evaluate(args: argparse.Namespace) -> int:
    from hydro_bringup.closed_loop.plugins import PluginError
    from hydro_bringup.closed_loop.scenario_files import resolve_scenario
    from hydro_bringup.evaluation import battery, contestants, plots, scorecard
    from hydro_msgs_py.scenario import ScenarioError, load_params_file
    from hydro_plant.params import ParameterError

    if args.law is None and args.no_paper:
        return usage_error("evaluate: --no-paper needs a LAW to judge")
    try:
        base = load_params_file(resolve_scenario(BASE))
        cases = battery.case_named(base, args.case)
        field = [] if args.no_paper else contestants.paper_laws()
        if args.law is not None:
            field.append(contestants.plugin_contestant(args.law, args.params))
        args.out.mkdir(parents=True, exist_ok=True)
    except (PluginError, ScenarioError, ValueError) as exc:
        return usage_error(f"evaluate: {describe(exc)}")
    except OSError as exc:
        return usage_error(f"evaluate: {describe(exc)}")
    runs: dict[str, dict[str, Any]] = defaultdict(dict)
    keep = None if args.no_plots else (lambda who, case, rec: runs[case].__setitem__(who, rec))
    try:
        card = scorecard.evaluate(field, cases, base, args.duration, keep=keep)
    except (PluginError, ParameterError) as exc:
        print(f"hydro evaluate: {describe(exc)}")
        return EXIT_FAILED
    titles = {c.name: c.title for c in cases}
    card["plots"] = [plots.case_plot(case, titles[case], by, args.out / f"{case}.png").name
                     for case, by in runs.items()]
    (args.out / "scorecard.json").write_text(json.dumps(_json_safe(card), indent=2) + "\n")
    text = scorecard.markdown(card)
    (args.out / "scorecard.md").write_text(text)
    print(text.split("\nCases:")[0])
    print(f"hydro evaluate: {args.out}/scorecard.md, scorecard.json, {len(card['plots'])} plots")
    return EXIT_OK


SUBCOMMAND = Subcommand("evaluate", "judge a controller: a fixed battery of cases and a "
                        "scorecard beside the paper's four laws", _arguments, evaluate)
