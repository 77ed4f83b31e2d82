"""``hydro figures``: the paper's Figures 2-7 as PNG, from bags or the direct engine.

    hydro figures --bags DIR [--out OUT] [--force]   # bags DIR/fig2 ... DIR/fig7
    hydro figures --from-engine config/ [--out OUT]  # runs config/fig2.yaml ... fig7.yaml
What each figure shows, and the committed ones: docs/analysis.md, "Figures".
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Final

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from hydro_bringup.analysis import plots  # noqa: E402
from hydro_bringup.analysis.bagdata import DataError, RunData, load_bag  # noqa: E402
from hydro_bringup.analysis.engine_runs import run_engine  # noqa: E402
from hydro_bringup.cli_support import Subcommand, describe, positive_float  # noqa: E402

FIGURES: Final = (2, 3, 4, 5, 6, 7)
HELP = "regenerate the paper's Figures 2-7 as PNG"
"""One-line help of ``hydro figures``."""
CAPTIONS: Final[dict[int, str]] = {
    2: "First-order SMC, linear surface (9), lambda = 50",
    3: "Second-order SMC (19), lambda = 50, h = 100",
    4: "SMC on the nonlinear surface (33)",
    5: "SMC on the nonlinear surface (33) with tanh smoothing",
    6: "Observer and system, controller with state feedback",
    7: "Observer and system, controller with estimated-state feedback",
}
OBSERVER_FIGURES: Final = frozenset({6, 7})


def figure(number: int, run: RunData, path: Path) -> Path:
    """Draw Figure ``number`` of the paper from ``run`` and write it to ``path``."""
    if number not in CAPTIONS:
        raise ValueError(f"the paper has Figures {FIGURES[0]}-{FIGURES[-1]}; got {number}")
    observer = number in OBSERVER_FIGURES
    fig, axes = plt.subplots(4 if observer else 3, 1, figsize=(8, 12 if observer else 9),
                             sharex=True)
    if observer:
        plots.position_axes(axes[0], [run], zoom=False, estimate=True)
        axes[0].set_title("x3 and z3")
        plots.velocity_axes(axes[1], [run])
        axes[1].set_title("x2 and z~2")
        plots.pressure_axes(axes[2], [run])
        axes[2].set_title("x1 and z~1")
        axes[2].legend(loc="upper left", fontsize=8)  # the zoom takes the lower right
        errors = plots.estimation_errors(run)
        if errors is not None:
            um = [((run.position - run.x3_ref) * 1e6, "C0"), (errors[:, 2] * 1e6, "C3")]
            for ax, series, label, span in (
                (axes[0], um, "x3 - x3ref (blue), z3 - x3 (red) [um]", 1.0),
                (axes[1], [(errors[:, 1], "C3")], "z~2 - x2 [m/s]", 1e-3),
                (axes[2], [(errors[:, 0] * 1e-5, "C3")], "z~1 - x1 [bar]", 0.1),
            ):
                inset = plots.series_inset(ax, run.t, series, span)
                if inset is not None:
                    inset.set_title(f"{label}, last 10 % (zoom)", fontsize=7)
        plots.current_axes(axes[3], [run], zoom=True)
        axes[3].set_title("valve current u")
    else:
        plots.position_axes(axes[0], [run], zoom=True, estimate=False)
        axes[0].set_title("rod position x3")
        plots.pressure_axes(axes[1], [_system_only(run)])
        axes[1].set_title("pressure difference x1")
        plots.current_axes(axes[2], [run])
        axes[2].set_title("valve current u")
    for ax in axes[:-1]:
        ax.set_xlabel("")
    fig.suptitle(f"Figure {number}: {CAPTIONS[number]}\n({run.source})", fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=plots.DPI)
    plt.close(fig)
    return path


def _system_only(run: RunData) -> RunData:
    """The run without its estimate (Figures 2-5 show the system only)."""
    return dataclasses.replace(run, z_hat=None)


DEFAULT_OUT: Final = Path("reports/figures")
"""Where the PNGs go without ``--out`` (reports/ is not tracked)."""


def figure_path(out: Path, number: int) -> Path:
    """OUT/figN.png, the file of Figure ``number``."""
    return out / f"fig{number}.png"


def existing(out: Path, numbers: Sequence[int]) -> list[Path]:
    """The figure files among ``numbers`` that already exist in ``out``."""
    return [p for p in (figure_path(out, n) for n in numbers) if p.exists()]


def find_bag(directory: Path, number: int) -> Path | None:
    """DIR/figN, the bag of Figure N, if it exists."""
    candidate = directory / f"fig{number}"
    return candidate if candidate.is_dir() else None


def configure_parser(parser: argparse.ArgumentParser) -> None:
    source = parser.add_mutually_exclusive_group(required=True)
    source.add_argument(
        "--bags", type=Path, metavar="DIR", help="directory holding the bags fig2 ... fig7"
    )
    source.add_argument(
        "--from-engine",
        type=Path,
        metavar="CONFIG_DIR",
        help="run the direct engine for CONFIG_DIR/fig2.yaml ... fig7.yaml",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=DEFAULT_OUT,
        help=f"the PNGs go to OUT/figN.png (default {DEFAULT_OUT}/); figure files that exist "
        "there are refused without --force (e.g. --out docs/figures, the committed ones)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="overwrite the figure files that exist in OUT",
    )
    parser.add_argument(
        "--only",
        type=int,
        nargs="+",
        choices=FIGURES,
        metavar="N",
        help="only these figures (default 2-7)",
    )
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        help="with --from-engine: run duration [s] (default the file's)",
    )


def _error(message: str) -> int:
    print(f"hydro figures: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Entry point of ``hydro figures``."""
    numbers = sorted(set(args.only or FIGURES))
    if args.out.exists() and not args.out.is_dir():
        return _error(f"{args.out}: not a directory (--out names the folder of the PNGs)")
    there = existing(args.out, numbers)
    if there and not args.force:
        return _error(f"{', '.join(map(str, there))} exist: pass --force to overwrite "
                      f"{'it' if len(there) == 1 else 'them'}, or choose another --out")
    written: list[Path] = []
    skipped: list[str] = []
    for number in numbers:
        try:
            if args.from_engine is not None:
                config = args.from_engine / f"fig{number}.yaml"
                if not config.is_file():
                    skipped.append(f"fig{number}: no {config}")
                    continue
                data = run_engine(config, args.duration, name=f"fig{number}")
            else:
                if not args.bags.is_dir():
                    return _error(f"{args.bags}: no such directory")
                found = find_bag(args.bags, number)
                if found is None:
                    skipped.append(f"fig{number}: no bag {args.bags / f'fig{number}'}")
                    continue
                data = load_bag(found, name=f"fig{number}")
            path = figure(number, data, figure_path(args.out, number))
        except (DataError, ValueError, OSError) as exc:
            return _error(describe(exc))
        written.append(path)
        print(f"Figure {number}: {path}")
    for line in skipped:
        print(f"hydro figures: skipped {line}", file=sys.stderr)
    if not written:
        return _error("no figure written")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hydro_bringup.analysis.figures``: the same as ``hydro figures``."""
    parser = argparse.ArgumentParser(prog="hydro figures", description=__doc__.split("\n\n")[0])
    configure_parser(parser)
    return run(parser.parse_args(argv))


SUBCOMMAND = Subcommand("figures", HELP, configure_parser, run)

if __name__ == "__main__":
    raise SystemExit(main())
