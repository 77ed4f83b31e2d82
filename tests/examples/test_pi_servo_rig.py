"""The example controller on the rig, as a user runs it: its executable under `hydro run`
driving fig7 from sample 0, swapped with the paper's nested SMC at runtime both ways, and its
law as a plugin in the composed rig giving the node's trajectory to the bit."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from hydro_bringup.analysis.bagdata import RunData, load_bag
from hydro_bringup.composed.runner import ComposedRunner
from hydro_bringup.running.graph import GraphRunner, run_graph
from hydro_msgs_py import bag, cdr, topics

ROOT = Path(__file__).resolve().parents[2]
FIG7 = ROOT / "config" / "fig7.yaml"
PI = "pi_servo_controller"
EXE = str(Path(sys.prefix) / "bin" / "pi_servo_controller_node")
DURATION = 0.02  # 1000 samples of Te = 20 us
TE_NS = 20_000


def _senders(out: Path) -> list[tuple[int, str]]:
    got = (cdr.read_command(m.data, TE_NS) for m in bag.read_messages(out, [topics.COMMAND]))
    return sorted((k, sender) for sender, k, _ in filter(None, got))


def test_the_node_and_the_plugin_give_one_trajectory(tmp_path: Path) -> None:
    node_bag, plugin_bag = tmp_path / "node", tmp_path / "plugin"
    result = run_graph(FIG7, node_bag, duration=DURATION, processes=True, active=PI,
                       external=[(PI, [EXE])])
    assert result.ok, result.status_line()
    assert {s for _, s in _senders(node_bag)} == {f"/{PI}"}
    config = tmp_path / "fig7_pi.yaml"
    config.write_text(FIG7.read_text().replace(
        "hydro_plant:\n  ros__parameters:\n",
        "hydro_plant:\n  ros__parameters:\n    composed: {law: pi_servo}\n", 1))
    node, plugin = load_bag(node_bag), _composed(config, plugin_bag)
    assert node.u is not None and plugin.u is not None
    np.testing.assert_array_equal(node.u.view(np.uint64), plugin.u.view(np.uint64))
    np.testing.assert_array_equal(node.x.view(np.uint64), plugin.x.view(np.uint64))
    builtin = _composed(FIG7, tmp_path / "builtin")
    assert builtin.u is not None and np.any(node.u != builtin.u)  # the example's law ran
    # hydro report names what drove each run
    assert (node.controller, plugin.controller, builtin.controller) == (
        f"/{PI}", "plugin pi_servo", "nested_smc_tanh")


def _composed(config: Path, out: Path) -> RunData:
    with ComposedRunner(config, out, duration=DURATION, timing="lockstep") as runner:
        result = runner.run()
    assert result.ok, result.status_line()
    return load_bag(out)


def test_the_example_and_the_nested_smc_swap_at_runtime_both_ways(tmp_path: Path) -> None:
    """Lockstep across processes: ours drives, the example (configured by the runner, a
    standby) takes over at sample 300 and hands back at sample 600; no sample lost, each
    applied from the controller active for it."""
    out = tmp_path / "bag"
    with GraphRunner(FIG7, out, duration=DURATION, processes=True,
                     external=[(PI, [EXE])]) as runner:
        runner.at(300, lambda r: r.switch_to(PI))
        runner.at(600, lambda r: r.switch_to("hydro_controller"))
        result = runner.run()
        switches = list(runner.switches)
    assert result.ok, result.status_line()
    assert [s.ok for s in switches] == [True, True]
    senders = _senders(out)
    ks = [k for k, _ in senders]
    assert sorted(set(ks)) == list(range(1000))  # every sample commanded
    # the currents applied (the first admitted command of each sample) came from the one
    # active for it, in three spans; a command both sent at a handover is a stale second
    data = load_bag(out)
    assert [c[0] for c in data.controllers] == ["/hydro_controller", f"/{PI}",
                                                "/hydro_controller"]
    assert data.controller == f"nested_smc_tanh, /{PI}"
