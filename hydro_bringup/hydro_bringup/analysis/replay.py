"""``hydro replay``: play a recorded run back live, or redrive it offline through new cores.

    hydro replay BAG [--topics T ...] [--rate R] [--loop] [--step-on TOPIC]
    hydro replay BAG --redrive CONFIG --out DIR      # hydro_bringup.analysis.redrive
Raw CDR, the contract's QoS, /clock from the bag: docs/analysis.md, "Live replay".
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Final

from hydro_bringup.analysis.bagdata import DataError, check_bag, read_run_config
from hydro_bringup.analysis.redrive import bag_topics, redrive, sample_time_ns
from hydro_bringup.cli_support import Subcommand, nonnegative_float, positive_float
from hydro_bringup.closed_loop.scenario import PLANT
from hydro_msgs_py import bag, convert, qos, topics

DISCOVERY_RANGE: Final = "ROS_AUTOMATIC_DISCOVERY_RANGE"
HELP = "play a bag back live, or redrive it offline through new cores"
"""One-line help of ``hydro replay``."""


def keep_dds_local() -> None:
    """DDS discovery on this machine only, unless the caller chose otherwise."""
    if not os.environ.get(DISCOVERY_RANGE):
        os.environ[DISCOVERY_RANGE] = "LOCALHOST"


def message_class(type_name: str) -> Any:
    """The rclpy message class of 'pkg/msg/Type' (imported from the installed interfaces)."""
    parts = type_name.split("/")
    if len(parts) == 2:
        parts = [parts[0], "msg", parts[1]]
    if len(parts) != 3 or not all(parts):
        raise DataError(f"{type_name!r} is not a message type name like pkg/msg/Type")
    package, namespace, name = parts
    try:
        module = importlib.import_module(f"{package}.{namespace}")
        return getattr(module, name)
    except (ImportError, AttributeError):
        raise DataError(f"message type {type_name} is not installed") from None


def publisher_qos(topic: str, timing: str) -> Any:
    """The contract's profile of ``topic`` (history deepened for reliable topics)."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    if topic in topics.MESSAGE_TYPES:
        profile = qos.qos_for(topic, timing)
        if profile.reliability == ReliabilityPolicy.RELIABLE:
            profile.depth = max(profile.depth, qos.RECORDING_DEPTH)
        return profile
    return QoSProfile(depth=qos.RECORDING_DEPTH)


def replay(
    directory: str | Path,
    wanted: Iterable[str] | None = None,
    rate: float = 1.0,
    loop: bool = False,
    context: Any = None,
    wait_for_subscribers: float = 0.0,
    stop: threading.Event | None = None,
    on_publish: Callable[[bag.BagMessage], None] | None = None,
    step_on: str | None = None,
    step_timeout: float = 10.0,
) -> int:
    """Republish a bag's messages (raw CDR) paced by sample time; return how many were sent.

    rate: 1 real time, 0 as fast as possible. context: an initialised rclpy Context to use
    (one is created and shut down otherwise). wait_for_subscribers: wait up to this many
    seconds for every publisher to match a subscription before the first message. stop: set
    it to end a (looping) replay. step_on: a lockstep replay: before the messages of a new
    sample, wait (up to step_timeout seconds, else DataError) until this topic has answered the
    previous sample (a message stamped with its sample time), e.g. the live controller's
    command; lockstep nodes then never lose a sample, however fast the replay.
    """
    import rclpy
    from rclpy.context import Context
    from rclpy.duration import Duration
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import ReliabilityPolicy

    if rate < 0.0:
        raise ValueError(f"rate must be >= 0 (0: as fast as possible); got {rate}")
    path = check_bag(directory)
    available = bag_topics(path)
    if not any(t.endswith(tuple(topics.ALL_TOPICS)) for t in available):
        raise DataError(f"{path}: not a rig bag (none of its topics is the rig's: "
                        f"{', '.join(sorted(available)) or 'no topics'})")
    names = list(available) if wanted is None else list(dict.fromkeys(wanted))
    unknown = [t for t in names if t not in available]
    if unknown:
        raise DataError(
            f"{path}: topics not in the bag: {', '.join(unknown)} "
            f"(it has {', '.join(sorted(available))})"
        )
    timing = str(read_run_config(path).value(PLANT, "timing", qos.LOCKSTEP))
    timing = timing if timing in qos.TIMINGS else qos.LOCKSTEP
    classes = {t: message_class(available[t]) for t in names}
    answer_type = None
    if step_on is not None:
        if step_on in names:
            raise DataError(f"--step-on {step_on} is also replayed; leave it out of --topics")
        answer_type = topics.MESSAGE_TYPES.get(step_on) or available.get(step_on)
        if answer_type is None:
            raise DataError(f"--step-on {step_on}: unknown topic type (not in the contract or bag)")
    own_context = context is None
    if own_context:
        keep_dds_local()
        context = Context()
        rclpy.init(context=context)
    stop = stop or threading.Event()
    sent = 0
    try:
        node = rclpy.create_node("hydro_replay", context=context, start_parameter_services=False)
        executor = SingleThreadedExecutor(context=context)
        answered = [-1]  # sample time [ns] of the latest answer on step_on

        def on_answer(msg: Any) -> None:
            stamp = msg.header.stamp
            answered[0] = int(stamp.sec) * convert.NS_PER_S + int(stamp.nanosec)

        def wait_for_answer(sample_ns: int) -> None:
            deadline = time.monotonic() + step_timeout
            while answered[0] < sample_ns and not stop.is_set():
                if time.monotonic() > deadline:
                    raise DataError(
                        f"no answer on {step_on} for the sample at t = {sample_ns * 1e-9:.6f} s "
                        f"within {step_timeout:g} s"
                    )
                executor.spin_once(timeout_sec=0.005)

        try:
            publishers = {
                t: node.create_publisher(classes[t], t, publisher_qos(t, timing)) for t in names
            }
            if step_on is not None:
                profile = (
                    qos.recording_qos(step_on, timing)
                    if step_on in topics.MESSAGE_TYPES
                    else publisher_qos(step_on, timing)
                )
                node.create_subscription(
                    message_class(answer_type or ""), step_on, on_answer, profile
                )
                executor.add_node(node)
            deadline = time.monotonic() + wait_for_subscribers
            while time.monotonic() < deadline and not stop.is_set():
                if all(p.get_subscription_count() > 0 for p in publishers.values()):
                    break
                time.sleep(0.01)
            while not stop.is_set():
                wall0 = time.monotonic()
                sim0: int | None = None
                current: int | None = None
                answered[0] = -1
                for message in bag.read_messages(path, names):
                    if stop.is_set():
                        break
                    sim = sample_time_ns(message)
                    if step_on is not None and current is not None and sim > current:
                        wait_for_answer(current)
                    current = sim if current is None else max(current, sim)
                    if rate > 0.0:
                        sim0 = sim if sim0 is None else sim0
                        delay = wall0 + (sim - sim0) / (rate * 1e9) - time.monotonic()
                        if delay > 0.0 and stop.wait(delay):
                            break
                    publishers[message.topic].publish(message.data)
                    sent += 1
                    if on_publish is not None:
                        on_publish(message)
                if step_on is not None and current is not None and not stop.is_set():
                    wait_for_answer(current)
                if not loop:
                    break
            for publisher in publishers.values():
                if publisher.qos_profile.reliability == ReliabilityPolicy.RELIABLE:
                    publisher.wait_for_all_acked(Duration(seconds=2))
        finally:
            executor.shutdown()
            node.destroy_node()
    finally:
        if own_context:
            context.try_shutdown()
    return sent


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", metavar="BAG", help="rosbag2 directory")
    parser.add_argument(
        "--topics",
        nargs="+",
        default=None,
        metavar="TOPIC",
        help="replay only these topics (default: all)",
    )
    parser.add_argument(
        "--rate",
        type=nonnegative_float,
        default=1.0,
        help="playback rate in sim time: 1 real time, 0 as fast as possible",
    )
    parser.add_argument("--loop", action="store_true", help="play again from the start")
    parser.add_argument(
        "--wait-for-subscribers",
        type=nonnegative_float,
        default=0.0,
        metavar="SECONDS",
        help="wait up to SECONDS for every topic to have a subscriber",
    )
    parser.add_argument(
        "--step-on",
        default=None,
        metavar="TOPIC",
        help="lockstep replay: before each new sample wait for TOPIC's answer to the previous "
        "one (e.g. /hydro/controller/command from a live controller)",
    )
    parser.add_argument(
        "--step-timeout",
        type=positive_float,
        default=10.0,
        metavar="SECONDS",
        help="with --step-on: give up when an answer takes longer (default 10)",
    )
    parser.add_argument(
        "--redrive",
        type=Path,
        default=None,
        metavar="CONFIG",
        help="offline: run the observer and controller of CONFIG over the "
        "recorded measurements and commands (open loop)",
    )
    parser.add_argument(
        "--out",
        type=Path,
        default=None,
        help="with --redrive: the new bag's directory (must not exist or be empty)",
    )


def _error(message: str) -> int:
    print(f"hydro replay: error: {message}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Entry point of ``hydro replay``."""
    try:
        if args.redrive is not None:
            if args.out is None:
                return _error("--redrive needs --out DIR for the new bag")
            result = redrive(args.bag, args.redrive, args.out)
            for warning in result.warnings:
                print(f"hydro replay: warning: {warning}", file=sys.stderr)
            print(f"redrive: {result.samples} samples -> {result.out}")
            print(
                "  max |estimate - recorded| [z~1 Pa, z~2 m/s, z3 m]: "
                + ", ".join(f"{v:.3g}" for v in result.estimate_max_abs_difference)
            )
            print(
                f"  max |command - recorded| = {result.command_max_abs_difference:.3g} A; "
                f"guards: observer {result.observer_guards}, "
                f"controller {result.controller_guards}"
            )
            return 0
        if args.out is not None:
            return _error("--out is only for --redrive")
        stop = threading.Event()
        try:
            sent = replay(
                args.bag,
                args.topics,
                args.rate,
                args.loop,
                wait_for_subscribers=args.wait_for_subscribers,
                stop=stop,
                step_on=args.step_on,
                step_timeout=args.step_timeout,
            )
        except KeyboardInterrupt:
            stop.set()
            return 0
        if sent == 0:
            return _error(f"{args.bag}: no message to replay (an empty bag?)")
        print(f"replayed {sent} messages from {args.bag}")
        return 0
    except (DataError, bag.BagError, ValueError, OSError) as exc:
        return _error(" ".join(str(exc).split()))


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m hydro_bringup.analysis.replay``: the same as ``hydro replay``."""
    parser = argparse.ArgumentParser(prog="hydro replay", description=__doc__.split("\n\n")[0])
    configure_parser(parser)
    return run(parser.parse_args(argv))


SUBCOMMAND = Subcommand("replay", HELP, configure_parser, run)

if __name__ == "__main__":
    raise SystemExit(main())
