"""The plant node's parameters: one table, the bounds written once (Spec derives the one-line
error's "allowed" text from them), the defaults taken from the cores' dataclasses.

watchdog.*, lockstep.* and faults.*: docs/safety.md.
"""

from __future__ import annotations

from typing import Final

from rclpy.parameter import Parameter

from hydro_node_common import Spec, common_specs, expected_subscribers_spec
from hydro_plant.disturbance import DISTURBANCE_KINDS
from hydro_plant.faults import MAX_DELAY_SAMPLES, FaultConfig
from hydro_plant.limits import RATED_CURRENT
from hydro_plant.model import DK_L_MULTIPLE, VALVE_BANDWIDTH_MAX
from hydro_plant.params import ServoParams
from hydro_plant.watchdog import ON_TIMEOUT, Safety

_FAULTS = FaultConfig()  # every fault off
# a velocity perturbation no faster than the valve drives the rod (hydro_plant.model.Plant)
_REACH = "a finite number with |d| <= k rated_current sqrt(Ps - Pr) / S"
_SAFETY = Safety()
# faults.* are read-only: the sensor chain carries state (delay line, random streams) from
# sample 0 on

PLANT_SPECS: Final[tuple[Spec, ...]] = (
    *common_specs(ServoParams),
    Spec("dk_l", 25000.0, "stiffness uncertainty added to model.kl [N/m] (true plant only)",
         f"a finite number in (-model.kl, {DK_L_MULTIPLE:g} model.kl]"),
    Spec("disturbance.kind", "constant", "velocity perturbation d(t) of eq. (3)",
         choices=DISTURBANCE_KINDS),
    Spec("disturbance.value", 0.1, "constant/step level of d [m/s]", _REACH),
    Spec("disturbance.t_step", 0.0, "step time of d [s]", low=0.0),
    Spec("disturbance.amplitude", 0.1, "sine amplitude of d [m/s]", _REACH),
    Spec("disturbance.frequency", 1.0, "sine frequency of d [Hz]", low=0.0),
    Spec("disturbance.offset", 0.0, "sine offset of d [m/s]", _REACH),
    Spec("disturbance.times", Parameter.Type.DOUBLE_ARRAY,
         "piecewise d: switching times [s], increasing", "an increasing list of numbers"),
    Spec("disturbance.values", Parameter.Type.DOUBLE_ARRAY,
         "piecewise d: levels [m/s], one per time", "a list of numbers, each " + _REACH),
    Spec("substeps", 1, "RK4 steps per control period", read_only=True, low=1, high=1000),
    Spec("u_max", 0.0, "valve current saturation [A]; 0 = none (the paper has none)", low=0.0),
    Spec("rated_current", RATED_CURRENT, "the valve's physical current limit [A], always "
         "applied before u_max; at most the rig valve's (docs/safety.md)", read_only=True,
         low=0.0, low_open=True, high=RATED_CURRENT),
    Spec("valve.bandwidth", 0.0, "servo-valve dynamics: the bandwidth of a first-order spool "
         "lag between the command and the current of (1) [Hz]; 0 = none (the paper)",
         read_only=True, low=0.0, high=VALVE_BANDWIDTH_MAX),
    Spec("initial_state", [0.0, 0.0, 0.0], "x(0) = [x1 Pa, x2 m/s, x3 m]",
         "a list of 3 numbers [x1 Pa, x2 m/s, x3 m]", read_only=True),
    Spec("publish_pressure", False, "publish x1 on /hydro/plant/pressure_difference",
         read_only=True),
    Spec("publish_truth", True, "publish the ground truth on /hydro/plant/truth (for "
         "recording; a real rig has no such topic)", read_only=True),
    Spec("ideal_state_sensor", False, "measure the whole state: velocity x2 on the position "
         "topic and x1 on the pressure topic (for full-state feedback)", read_only=True),
    Spec("faults.seed", _FAULTS.seed, "fault: seed of the fault random streams", read_only=True,
         low=0),
    Spec("faults.bias", _FAULTS.bias, "fault: constant offset added to the measured position "
         "[m]", read_only=True),
    Spec("faults.noise_std", _FAULTS.noise_std, "fault: std of the Gaussian position noise [m]",
         read_only=True, low=0.0),
    Spec("faults.quantization", _FAULTS.quantization, "fault: encoder resolution q [m]; 0 = off",
         read_only=True, low=0.0),
    Spec("faults.delay_samples", _FAULTS.delay_samples, "fault: measurement delay [samples]",
         read_only=True, low=0, high=MAX_DELAY_SAMPLES),
    Spec("faults.drop_probability", _FAULTS.drop_probability, "fault: probability that a "
         "sample is not published", read_only=True, low=0.0, high=1.0),
    Spec("faults.coil_open_at", _FAULTS.coil_open_at, "fault: time from which the valve current "
         "is 0 [s]; < 0 = never", read_only=True),
    Spec("faults.pressure_noise_std", _FAULTS.pressure_noise_std, "fault: std of the Gaussian "
         "pressure-difference noise [Pa]", read_only=True, low=0.0),
    Spec("watchdog.timeout", _SAFETY.watchdog_timeout, "realtime: apply "
         "watchdog.failsafe_current when no fresh command has arrived for this long [s of wall "
         "time]; 0 = no watchdog", low=0.0, run_locked=True),
    Spec("watchdog.failsafe_current", _SAFETY.failsafe_current, "valve current applied while "
         "the watchdog is tripped, and by lockstep.on_timeout 'failsafe' [A] (saturated by "
         "u_max like any command; within +-rated_current)", low=-RATED_CURRENT,
         high=RATED_CURRENT, run_locked=True),
    Spec("lockstep.on_timeout", _SAFETY.on_timeout, "lockstep: what to do with a sample nobody "
         "answers within lockstep.timeout: wait (for ever; deterministic), hold (integrate it "
         "under the last command) or failsafe (under watchdog.failsafe_current)", read_only=True,
         choices=ON_TIMEOUT),
    Spec("lockstep.timeout", _SAFETY.lockstep_timeout, "lockstep: wall time a sample waits for "
         "its command before lockstep.on_timeout acts [s] (unused with 'wait')", read_only=True,
         low=0.0, low_open=True),
    Spec("lockstep.no_controller_timeout", _SAFETY.no_controller_timeout, "lockstep with "
         "on_timeout 'wait': wall time a sample may wait while no controller is active before "
         "the run fails, naming what the command topic's senders lack [s]; 0 = wait for ever",
         read_only=True, low=0.0),
    Spec("lockstep.await_estimate", False, "lockstep: also wait for the observer's estimate of "
         "each sample before the next one, where the observer runs beside the loop (the graph "
         "runner sets it): unpaced, it falls behind on a busy machine and loses samples",
         read_only=True),
    Spec("composed.monitor_rate", 1000.0, "composed rig (hydro run --composed): rate of the "
         "rig's topics [Hz of wall time]; the bag holds every sample", read_only=True,
         low=1.0, high=100000.0),
    Spec("composed.law", "", "composed rig and direct engine: the law plugin (entry point of "
         "group hydro_rig.laws) that commands in place of the controller's law; '' = the "
         "controller's (docs/controllers.md)", read_only=True),
    Spec("composed.law_node", "", "the section of the scenario file with the law plugin's "
         "parameters; '' = the plugin's NODE_NAME", read_only=True),
    Spec("start.hold", False, "hold sample 0 until this is set to false (the graph runner's "
         "start signal, once its recorder has matched every publisher and it has each node's "
         "parameters)"),
    expected_subscribers_spec("position", 2),  # the observer and the controller
    expected_subscribers_spec("pressure_difference", 0),
    expected_subscribers_spec("truth", 0),
    expected_subscribers_spec("clock", 0),
)
"""The plant's parameters, in the order they are declared."""
