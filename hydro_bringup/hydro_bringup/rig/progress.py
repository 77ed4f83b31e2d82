"""The progress bar of a run (``hydro run``, ``hydro record``): tqdm on stderr
(:class:`ProgressBar`); docs/design.md, "The layers".
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from typing import TextIO

from tqdm import tqdm

Progress = Callable[[int, int, float], None]
"""progress(sample, samples, wall seconds since sample 0): what a runner calls as it goes."""


class ProgressBar:
    """Called as the graph runner's ``progress(sample, samples, wall_s)``; :meth:`end` closes
    the bar (its last state stays on the terminal).

    ``12%|##        | 2400/20000 [00:01<00:08, 2.1ksample/s, t=0.0480/0.4000 s, RTF 0.042]``

    Silent when the stream is not a terminal (tqdm's ``disable=None``): a log file or a pipe
    gets no carriage returns, only the run's summary.
    """

    def __init__(self, te: float, stream: TextIO | None = None) -> None:
        self.te = te
        self.stream = stream if stream is not None else sys.stderr
        self._bar: tqdm | None = None

    def __call__(self, sample: int, samples: int, wall_s: float) -> None:
        if self._bar is None:
            self._bar = tqdm(total=samples, file=self.stream, disable=None, unit="sample",
                             unit_scale=True, dynamic_ncols=True, leave=True)
        rate = sample / wall_s if wall_s > 0 else 0.0
        self._bar.set_postfix_str(f"t={sample * self.te:.4f}/{samples * self.te:.4f} s, "
                                  f"RTF {rate * self.te:.3g}", refresh=False)
        self._bar.update(sample - self._bar.n)

    def end(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None
