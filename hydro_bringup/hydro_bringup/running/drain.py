"""The end of a graph run, read off the recorder and the plant: when the last messages are in
(the drain after the plant's last sample, or after a stop), and the run's verdict filled in
(a :class:`~hydro_bringup.rig.verdict.RunResult`: completion, losses, metrics). Every sample
the run reports must be in the bag (in realtime the truth only: the control path is best
effort there); docs/interfaces.md."""

from __future__ import annotations

from typing import Any

import numpy as np

from hydro_bringup.analysis.metrics import run_metrics
from hydro_bringup.closed_loop.scenario import PLANT, Scenario
from hydro_bringup.rig.ledger import SampleLedger, losses
from hydro_bringup.rig.verdict import RunResult
from hydro_bringup.running.plant_view import PlantView
from hydro_bringup.running.recorder import Recorder
from hydro_msgs_py import topics
from hydro_msgs_py.qos import LOCKSTEP, REALTIME
from hydro_plant.pacing import reported_latency


class Outcome:
    """The questions the runner asks at the end of a run, of its recorder and plant."""

    def __init__(self, recorder: Recorder, scenario: Scenario, timing: str,
                 plant: PlantView) -> None:
        self.recorder = recorder
        self.scenario = scenario
        self.timing = timing
        self.plant = plant

    def drained(self, nodes: list[str], parameters_in: bool) -> bool:
        """After the plant: the recorder's last samples and each node's final report are in
        (``parameters_in``: and every node's parameters). Lockstep loses nothing, so it waits
        for every sample; realtime (best effort) and a failed run only for the plant's
        report."""
        rec = self.recorder
        if PLANT not in rec.finals:
            return self.plant.exit_code() is not None  # its final report may be lost with it
        if rec.errors or self.plant.failed():
            return True
        # the recorder takes u_k from the commands of active controllers only: it holds
        # refused commands until an 'active' announcement admits them (the transient-local
        # history may bring a controller's 'inactive' first, its 'active' a moment later)
        arbitration = rec.arbitration
        announced = bool(arbitration.arbiter.active()) or not arbitration.refused
        if self.timing == REALTIME:
            return announced
        # every sample on the truth, every published measurement answered, all reports
        # (but the observer's and controller's last sample may have been dropped)
        published, dropped = self.plant_published()
        needed = {topics.TRUTH: self.scenario.samples, topics.POSITION: published,
                  topics.ESTIMATE: published, topics.COMMAND: published}
        return (announced
                and all(rec.counts[t] >= m for t, m in needed.items() if t in rec.counts)
                and all(name in rec.finals for name in (nodes if not dropped else [PLANT]))
                and parameters_in)

    def stopped_at(self) -> int:
        """A stopped run reports the samples 0..R-1 its x3 topic had without a hole."""
        return self.recorder.ledgers[self.recorder.x3_topic].contiguous()

    def stop_drained(self, stopped_at: int) -> bool:
        """Every accounted topic has the samples a stopped run reports."""
        return not losses(self.accounted(), stopped_at, self.unpublished())

    def accounted(self) -> dict[str, SampleLedger]:
        """The rig topics whose every published sample must be in the bag."""
        ledgers = self.recorder.ledgers
        if self.timing == LOCKSTEP:
            return dict(ledgers)
        return {t: ledgers[t] for t in (topics.TRUTH,) if t in ledgers}

    def _plant_report(self) -> dict[str, str]:
        return self.recorder.last_reports().get(PLANT, {})

    def unpublished(self) -> dict[str, int]:
        """Samples of each topic the run never published (plant's last report): a sensor's
        dropped samples are not measured, estimated nor answered; a realtime overrun's not even
        published on the truth."""
        report = self._plant_report()
        try:
            dropped = int(report.get("dropped_samples", 0))
            overruns = int(report.get("overruns", 0))
        except ValueError:
            dropped = overruns = 0
        measured = (topics.POSITION, topics.PRESSURE_DIFFERENCE, topics.ESTIMATE, topics.COMMAND)
        return {t: overruns + (dropped if t in measured else 0) for t in self.recorder.ledgers}

    def plant_published(self) -> tuple[int, int]:
        """(measurements published, samples dropped) from the plant's last report."""
        report = self._plant_report()
        try:
            dropped = int(report.get("dropped_samples", 0))
            return int(report.get("published", self.scenario.samples - dropped)), dropped
        except ValueError:
            return self.scenario.samples, 0

    def collect(self, result: RunResult, *, setup_from: float, stopped_at: int | None,
                parameters: dict[str, dict[str, Any]]) -> None:
        """Fill in ``result`` from what the run recorded (``setup_from``: the monotonic time
        the runner started; ``stopped_at``: a stopped run's :meth:`stopped_at`)."""
        rec = self.recorder
        te, n = self.scenario.te, self.scenario.samples
        if result.error is None and rec.errors:  # an ERROR report after the plant's last
            result.error = rec.errors[0]  # sample (two controllers active at once) fails too
        result.faults = self.scenario.faults.describe()
        result.reports = rec.last_reports()
        result.parameters = dict(parameters)
        result.counts = dict(rec.counts)
        if rec.first_at is not None and rec.last_at is not None:
            result.setup_s = rec.first_at - setup_from
            result.wall_s = rec.last_at - rec.first_at
        try:
            result.diverged_at = int(result.reports.get(PLANT, {}).get("diverged_at", -1))
        except ValueError:
            result.diverged_at = -1
        if self.plant.exit_code() == 1 and result.diverged_at < 0:
            result.diverged_at = 0  # diverged, but its report did not come through
        result.k, result.x3, result.u = rec.series(n)  # the window: a long run's last samples
        result.latency_s = reported_latency(result.reports.get(PLANT, {})) or rec.latency_s()
        result.completed = self.completed(result, stopped_at)
        # every sample the run reports, of every accounted topic, is in the bag: a finished run
        # all n of them, an ended one those before where it ended
        finished = (result.error is None and not result.interrupted and result.diverged_at < 0
                    and PLANT in rec.finals)
        accounted = self.accounted()
        result.accounted = list(accounted)
        result.losses = losses(accounted, n if finished else result.completed,
                               self.unpublished())
        saturated = result.counter(PLANT, "saturated")
        if rec.summary is not None:  # longer than the window: the summary, and the window
            rec.summary.extend(result.k, result.x3, result.u)
            result.metrics = rec.summary.result(saturated)
        elif result.k.size >= 2:
            with np.errstate(all="ignore"):  # a diverged run's currents may overflow u**2
                result.metrics = run_metrics(result.k * te, result.x3, result.u,
                                             result.x3_ref, te, saturated)

    def completed(self, result: RunResult, stopped_at: int | None) -> int:
        """The samples the run completed: contiguous from 0 (lockstep), or all recorded
        (realtime), or the plant's count where a dropped sample leaves a gap; a stopped run's,
        no further than every accounted topic has them without a hole."""
        rec = self.recorder
        before = rec.evicted_contiguous  # samples summarised before the window, from 0 on
        contiguous = before + int(np.argmin(np.append(
            result.k == before + np.arange(result.k.size), False)))
        _, dropped = self.plant_published()
        if self.timing == REALTIME:
            completed = int(result.k.size) + (rec.summary.count if rec.summary else 0)
        elif rec.x3_topic == topics.TRUTH or not dropped:
            completed = contiguous
        else:  # the positions have gaps where samples were dropped: the plant's count
            completed = min(self.scenario.samples, result.counter(PLANT, "sample"))
        if stopped_at is None:
            return completed
        # a stopped run is complete up to where every accounted topic is: an observer beside
        # the loop (fig5) may not have published the last samples the plant had
        unpublished = self.unpublished()
        behind = [ledger.contiguous() for topic, ledger in self.accounted().items()
                  if not unpublished.get(topic)]
        return min(completed, stopped_at, *behind)


__all__ = ["Outcome"]
