"""The compiled closed loop in blocks of samples, its state carried from block to block
(:class:`BlockLoop`): the composed rig's loop, docs/design.md, "The composed rig".
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from hydro_bringup.closed_loop import compiled_loop as compiled
from hydro_bringup.closed_loop.plugins import LawPlugin, PythonStep, image
from hydro_bringup.closed_loop.scenario import Scenario
from hydro_controller.laws import Controller
from hydro_plant.faults import FaultConfig
from hydro_plant.params import Array


@dataclass(frozen=True)
class Block:
    """Samples k0 .. k0 + n - 1: views of the loop's buffers, valid until its next step."""

    k0: int
    x: Array  # (n, 3) true state x_k [Pa, m/s, m]
    z_hat: Array  # (n, 3) the observer's estimate z~_k
    u: Array  # (n,) the controller's command u_k [A]
    u_applied: Array  # (n,) the current the valve got
    measured: Array  # (n, 4) [y_k, pressure_k, 1.0 published / 0.0 dropped, 1.0 commanded]

    @property
    def n(self) -> int:
        return int(self.u.size)


def copy_block(block: Block) -> Block:
    """A block that outlives the loop's next step.

    Args:
        block: a block as :meth:`BlockLoop.step` returns it (views of the loop's buffers).

    Returns:
        The same samples in arrays of their own.
    """
    return Block(block.k0, block.x.copy(), block.z_hat.copy(), block.u.copy(),
                 block.u_applied.copy(), block.measured.copy())


def join_blocks(blocks: list[Block]) -> Block:
    """Consecutive blocks as one.

    Args:
        blocks: one block or more, each starting where the one before it ended.

    Returns:
        One block from the first's k0 (the block itself when there is one).
    """
    if len(blocks) == 1:
        return blocks[0]
    return Block(blocks[0].k0, *(np.concatenate([getattr(b, name) for b in blocks])
                                 for name in ("x", "z_hat", "u", "u_applied", "measured")))


class BlockLoop:
    """One run of ``scenario``'s compiled loop, ``capacity`` samples at most per step.

    The composed rig's loop (docs/design.md, "The composed rig"): the same compiled function as
    :func:`hydro_bringup.closed_loop.compiled_loop.simulate`, a block at a time, into buffers it
    reuses (sample k of a run computed by blocks is bit for bit sample k of one call), each
    block's samples given back with the measurement the plant publishes (after the sensor
    chain). Between two blocks the caller may replace the law (:meth:`set_controller`,
    :meth:`set_plugin`), hold it, or change the faults or the load: the state goes on unchanged.
    """

    def __init__(self, scenario: Scenario, capacity: int = 4096) -> None:
        """Load (or compile) the loop and compute nothing yet but the initial estimate.

        After it ``load_s`` is how long the loop took to load or compile (numba, its import
        too) and ``compiled_now`` whether it was compiled here, not loaded from the disk cache.

        Args:
            scenario: the run: its cores, initial states, faults and length.
            capacity: the most samples one :meth:`step` computes (the buffers' length).

        Raises:
            ValueError: the scenario holds a core of a type the compiled loop does not run.
            RuntimeError: the compiled cores are unavailable (numba missing, HYDRO_COMPILED=0).
        """
        t0 = time.monotonic()
        if not compiled.supports(scenario):
            raise ValueError("the composed loop runs the compiled cores only (a controller, "
                             "observer, plant or disturbance of another type)")
        loop = compiled.compiled_loop()
        if loop is None:
            raise RuntimeError("the composed loop needs the compiled cores (numba; "
                               "HYDRO_COMPILED=0 turns them off)")
        self._loop = loop
        self.scenario = scenario
        self.samples = scenario.samples
        self.capacity = max(1, capacity)
        self.k = 0  # the next sample
        self._law: Any
        self._law, self._variant = compiled.law_of(scenario.controller, (), ())
        self._python_law: PythonStep | None = None
        if scenario.law is not None:  # a plugin commands in place of the controller's law
            self.set_plugin(scenario.law)
        self._observer = compiled.observer_of(scenario.observer)
        self._use_observer = scenario.state_source == "observer"
        self._prepare_faults(scenario)
        x, z = np.asarray(scenario.x0, np.float64), np.asarray(scenario.z0, np.float64)
        y = x[2] if not self._pk.sensors else z[2]  # no measurement yet: z3(0), as the nodes
        zt = scenario.observer.estimate(scenario.observer.start(z), float(y))
        self.state = np.array([*x, *z, 0.0, y, x[0], 0.0, *zt, 0.0], dtype=np.float64)
        self.counts = np.array([0, 0, 0, 0, -1], dtype=np.int64)
        m = self.capacity
        self._x, self._z = np.empty((m, 3)), np.empty((m, 3))
        self._u, self._ua, self._ms = np.empty(m), np.empty(m), np.empty((m, 4))
        self.step(0)  # loads (or compiles) the loop now, not in the first block of a run
        self.load_s = time.monotonic() - t0
        self.compiled_now = compiled.cache_misses(loop) > 0

    def _prepare_faults(self, scenario: Scenario) -> None:
        n = self.samples
        held = getattr(self, "_pk", None)
        self._pk = compiled.plant_of(scenario, (), ())
        if held is not None:  # a hold or a fail-safe stays
            self._pk = self._pk._replace(hold_from=held.hold_from,
                                         failsafe_from=held.failsafe_from,
                                         failsafe_current=held.failsafe_current)
        active = scenario.faults.sensor_active
        self._draws = compiled.sensor_draws(scenario, n) if active else np.zeros((1, 3))
        self._line = np.zeros((n if active else 1, 2))

    @property
    def done(self) -> bool:
        return self.k >= self.samples

    @property
    def diverged_at(self) -> int:
        """The first sample whose state is not finite or beyond the stroke, -1 if none."""
        return int(self.counts[4])

    def step(self, count: int) -> Block:
        """Run the next samples.

        Args:
            count: how many; at most ``capacity`` are run, and none past the run's end.

        Returns:
            The samples run, as views valid until the next step (:func:`copy_block` keeps them).

        Raises:
            PluginError: a Python law plugin raised (one line).
        """
        k0 = self.k
        k1 = min(self.samples, k0 + max(0, min(count, self.capacity)))
        self._loop(k0, k1, self.scenario.te, self._pk, self._law, self._variant,
                   self._observer, self._use_observer, self._draws, self.state, self.counts,
                   self._line, self._x, self._z, self._u, self._ua, k0, self._ms)
        self.k = k1
        if self._python_law is not None:
            self._python_law.check()  # a Python law's exception: PluginError, one line
        n = k1 - k0
        return Block(k0, self._x[:n], self._z[:n], self._u[:n], self._ua[:n], self._ms[:n])

    def set_controller(self, controller: Controller) -> None:
        """The law of the samples from the next step on.

        A switch at a sample boundary: the laws hold no state of their own, so the new law's
        first command is bumpless as far as the state it is fed allows.

        Args:
            controller: a built-in law of hydro_controller.laws; it replaces any plugin.
        """
        self._law, self._variant = compiled.law_of(controller, (), ())
        self._python_law = None
        self.scenario = dataclasses.replace(self.scenario, controller=controller, law=None)

    def set_plugin(self, plugin: LawPlugin) -> None:
        """A law plugin commands from the next step on.

        Args:
            plugin: the plugin; a new instance of its law is fed (k, y, z~1, z~2, z3) of each
                commanded sample (hydro_bringup.closed_loop.plugins).

        Raises:
            PluginError: the plugin cannot be instantiated or its compiled step is unusable.
        """
        self.plugin_law = plugin.make(self.scenario.te)  # the instance the loop calls
        self._law, self._python_law = image(plugin, self.plugin_law)
        self._variant = -1
        self.scenario = dataclasses.replace(self.scenario, law=plugin)

    def hold(self) -> None:
        """From the next sample on no law commands: the last command is held (no controller is
        active), until :meth:`release`."""
        if self._pk.hold_from < 0:
            self._pk = self._pk._replace(hold_from=self.k)

    def failsafe(self, k: int, current: float) -> None:
        """From sample ``k`` on the valve gets a fixed current.

        Args:
            k: the first sample; the next one at the earliest.
            current: the valve's current [A].
        """
        self._pk = self._pk._replace(failsafe_from=max(k, self.k), failsafe_current=current)

    def release(self) -> None:
        """The law commands again from the next sample on (a controller is active)."""
        self._pk = self._pk._replace(hold_from=-1, failsafe_from=-1)

    def set_stiffness(self, dk_l: float) -> None:
        """The plant's stiffness uncertainty from the next step on (a step of the load mid-run;
        the state goes on unchanged).

        Args:
            dk_l: the stiffness uncertainty [N/m].
        """
        self._pk = self._pk._replace(dk_l=float(dk_l))

    @property
    def holding(self) -> bool:
        return self._pk.hold_from >= 0

    @property
    def in_failsafe(self) -> bool:
        return self._pk.failsafe_from >= 0

    def set_faults(self, faults: FaultConfig) -> None:
        """The fault configuration from the next step on (the sensor's delay line and random
        streams restart with it, as a plant node's reconfigured SensorChain would).

        Args:
            faults: the new configuration.
        """
        self.scenario = dataclasses.replace(self.scenario, faults=faults)
        self._prepare_faults(self.scenario)
