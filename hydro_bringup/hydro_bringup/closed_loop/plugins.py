"""Law plugins: a per-sample law of another package (entry point group ``hydro_rig.laws``) run
by the direct engine and the composed rig in place of the built-in law.

docs/controllers.md, A law in the composed rig (plugins), states the interface.
"""

from __future__ import annotations

import ctypes
import functools
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import EntryPoint, entry_points
from typing import Any, NamedTuple

import numpy as np

from hydro_msgs_py.scenario import params_for
from hydro_plant.compiled import numba_module
from hydro_plant.params import Array

GROUP = "hydro_rig.laws"
LAW_KEY = "composed.law"
"""The plant's parameter that names the plugin ('' for the built-in law)."""
LAW_NODE_KEY = "composed.law_node"
"""The plant's parameter that names the section of the law's parameters ('': NODE_NAME)."""
REALTIME_SHARE = 0.5
"""A Python law runs in realtime only if one call takes at most this share of Te (the plant,
the observer and the recording need the rest)."""
PROBE_CALLS = 100  # calls per round of the realtime probe (best of PROBE_ROUNDS)
PROBE_ROUNDS = 3
PLAIN = "python"
COMPILED = "compiled"


class PluginError(ValueError):
    """A law plugin that is not installed, does not load or refuses its parameters: one line."""


class PluginImage(NamedTuple):
    """A law as the compiled loop calls it: ``step`` a numba first-class function, the
    plugin's (state, params, k, y, z1, z2, z3) -> u, or (k, y, z1, z2, z3) -> u for a law
    called from Python; ``state`` and ``params`` its arrays (empty for Python)."""

    step: Any
    state: Array
    params: Array


def installed() -> dict[str, EntryPoint]:
    """The law plugins installed in this interpreter.

    Returns:
        The entry points of group ``hydro_rig.laws``, by name.
    """
    return {ep.name: ep for ep in entry_points(group=GROUP)}


def law_class(name: str) -> Any:
    """The entry point ``name``'s object (the class ``Law``), checked for the interface.

    Args:
        name: the entry point's name, as ``composed.law`` gives it.

    Returns:
        The loaded object, with NODE_NAME, PARAMETERS (finite float defaults) and command.

    Raises:
        PluginError: not installed, does not load, or lacks NODE_NAME, PARAMETERS, command.
    """
    found = installed()
    ep = found.get(name)
    if ep is None:
        known = ", ".join(sorted(found)) or "none"
        raise PluginError(f"{LAW_KEY} {name!r}: no law of that name is installed (entry "
                          f"points of group {GROUP}: {known}); install the package that "
                          "ships it")
    try:
        law = ep.load()
    except Exception as exc:  # a plugin's import error is its own: one line
        raise PluginError(f"{LAW_KEY} {name!r}: {ep.value} does not load "
                          f"({type(exc).__name__}: {exc})") from None
    node = getattr(law, "NODE_NAME", None)
    parameters = getattr(law, "PARAMETERS", None)
    if not isinstance(node, str) or not node or not isinstance(parameters, Mapping) \
            or not callable(getattr(law, "command", None)):
        raise PluginError(f"{LAW_KEY} {name!r}: {ep.value} is not a law (it needs NODE_NAME: "
                          "str, PARAMETERS: a mapping of names to floats and a command method)")
    for key, default in parameters.items():
        if not isinstance(key, str) or type(default) is not float or not math.isfinite(default):
            raise PluginError(f"{LAW_KEY} {name!r}: PARAMETERS[{key!r}] = {default!r}: "
                              "defaults must be finite floats")
    return law


@dataclass(frozen=True)
class LawPlugin:
    """The law a scenario selects, with its parameters' values (:func:`scenario_law`)."""

    name: str
    law: Any  # the entry point's class
    node: str  # the section of its parameters (its node's name)
    values: Mapping[str, float] = field(default_factory=dict)

    @property
    def defaults(self) -> Mapping[str, float]:
        return dict(self.law.PARAMETERS)

    def make(self, te: float) -> Any:
        """A new instance of the law for a run.

        Args:
            te: the run's sample period [s].

        Returns:
            ``Law(values, te)``.

        Raises:
            PluginError: the law refused its parameters (its exception as one line).
        """
        try:
            return self.law(dict(self.values), te)
        except Exception as exc:
            raise PluginError(f"{LAW_KEY} {self.name!r}: the parameters of {self.node} are "
                              f"refused ({type(exc).__name__}: {exc})") from None

    @property
    def has_compiled(self) -> bool:
        """Whether the law has a compiled form (``compiled()``)."""
        return callable(getattr(self.law, "compiled", None))


def plugin_name(per_node: Mapping[str, Mapping[str, Any]],
                overrides: Mapping[str, Any] | None = None) -> str:
    """``composed.law`` of a loaded parameter file: ``-p`` first, then the plant's section
    ('/**' merged in).

    Args:
        per_node: the file's parameters by node name.
        overrides: the ``-p`` values, by parameter name.

    Returns:
        The plugin's name; '' when unset (the built-in law).
    """
    plant = {**params_for("hydro_plant", per_node), **(overrides or {})}
    return str(plant.get(LAW_KEY, ""))


def scenario_law(per_node: Mapping[str, Mapping[str, Any]],
                 overrides: Mapping[str, Any] | None = None,
                 reserved: tuple[str, ...] = ()) -> LawPlugin | None:
    """The plugin a loaded parameter file selects, its values not yet read (:func:`with_values`
    once the file is checked).

    Args:
        per_node: the file's parameters by node name.
        overrides: the ``-p`` values, by parameter name.
        reserved: node names the law's section may not take (the rig's).

    Returns:
        The plugin and the section of its parameters; None for the built-in law.

    Raises:
        PluginError: see :func:`law_class`; a section name that is a rig node's.
    """
    name = plugin_name(per_node, overrides)
    if not name:
        return None
    law = law_class(name)
    plant = {**params_for("hydro_plant", per_node), **(overrides or {})}
    node = str(plant.get(LAW_NODE_KEY, "")).strip("/") or law.NODE_NAME
    if node in reserved:
        raise PluginError(f"{LAW_NODE_KEY} {node!r}: the law's parameters need a section of "
                          f"their own, not a rig node's ({', '.join(reserved)})")
    return LawPlugin(name, law, node)


def with_values(plugin: LawPlugin, per_node: Mapping[str, Mapping[str, Any]],
                overrides: Mapping[str, Any] | None = None) -> LawPlugin:
    """``plugin`` with its parameters' values.

    Args:
        plugin: as :func:`scenario_law` gives it.
        per_node: the file's parameters by node name; the plugin's section ('/**' merged in).
        overrides: the ``-p`` values, on top of the section.

    Returns:
        The plugin with a value for each name of PARAMETERS (the law's default where none is
        given); other names are ignored.

    Raises:
        ValueError: a given value is not a number.
    """
    given = {**params_for(plugin.node, per_node), **(overrides or {})}
    values = {key: float(given.get(key, default)) for key, default in plugin.defaults.items()}
    return LawPlugin(plugin.name, plugin.law, plugin.node, values)


class PythonStep:
    """A law's ``command`` as a C function the compiled loop calls (ctypes: the loop takes
    the interpreter for each call); an exception is kept, and :meth:`check` raises it."""

    def __init__(self, name: str, command: Callable[..., float]) -> None:
        self.name, self.command = name, command
        self.error: PluginError | None = None
        self.last_k = -1

        def guarded(k: int, y: float, z1: float, z2: float, z3: float) -> float:
            if self.error is not None:
                return math.nan
            try:
                self.last_k = k
                return float(command(k, y, z1, z2, z3))
            except BaseException as exc:  # noqa: BLE001 - kept, raised by check()
                self.error = PluginError(f"{LAW_KEY} {name!r}: command raised at sample {k} "
                                         f"({type(exc).__name__}: {exc})")
                return math.nan

        self.guarded = guarded
        prototype = ctypes.CFUNCTYPE(ctypes.c_double, ctypes.c_int64, ctypes.c_double,
                                     ctypes.c_double, ctypes.c_double, ctypes.c_double)
        self._callback = prototype(guarded)  # kept alive as long as the loop may call it

    def check(self) -> None:
        """Raise the exception the law's command raised (PluginError), if any."""
        if self.error is not None:
            raise self.error

    def address(self) -> int:
        return int(ctypes.cast(self._callback, ctypes.c_void_p).value or 0)


def _signatures(numba: Any) -> tuple[Any, Any]:
    t = numba.types
    f8 = t.float64
    compiled = f8(t.float64[::1], t.float64[::1], t.int64, f8, f8, f8, f8)
    return compiled, f8(t.int64, f8, f8, f8, f8)


def image(plugin: LawPlugin, law: Any) -> tuple[PluginImage, PythonStep | None]:
    """A law instance as the compiled loop calls it.

    Args:
        plugin: the plugin the law is of.
        law: an instance of ``plugin``'s law (:meth:`LawPlugin.make`).

    Returns:
        The PluginImage, and for a law without ``compiled()`` the PythonStep to
        :meth:`~PythonStep.check` after each call (None for a compiled law).

    Raises:
        RuntimeError: numba is not available (the compiled loop needs it).
        PluginError: ``compiled()`` does not give (step, state, params) that compile.
    """
    numba = numba_module()
    if numba is None:
        raise RuntimeError("a law plugin runs in the compiled loop only (numba; "
                           "HYDRO_COMPILED=0 turns it off)")
    compiled_sig, python_sig = _signatures(numba)
    maker = getattr(law, "compiled", None)
    if not callable(maker):
        step = PythonStep(plugin.name, law.command)
        address = _address_class(numba)(step.address, python_sig)
        return PluginImage(address, np.zeros(0), np.zeros(0)), step
    try:
        kernel, state, params = maker()
        state = np.ascontiguousarray(state, dtype=np.float64)
        params = np.ascontiguousarray(params, dtype=np.float64)
        py_func = getattr(kernel, "py_func", kernel)
        options = {k: v for k, v in getattr(kernel, "targetoptions", {}).items()
                   if k in ("fastmath", "error_model")}
        cfunc = numba.cfunc(compiled_sig, **options)(py_func)
    except Exception as exc:
        raise PluginError(f"{LAW_KEY} {plugin.name!r}: compiled() does not give a step that "
                          f"compiles as (state, params, k, y, z1, z2, z3) -> u "
                          f"({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
                          ) from None
    return PluginImage(cfunc, state, params), None


@functools.cache
def _address_class(numba: Any) -> type:
    """A numba first-class function at a C address (numba's WrapperAddressProtocol)."""
    import numba.experimental.function_type  # noqa: F401 - registers the protocol's typeof

    class Address(numba.types.WrapperAddressProtocol):
        def __init__(self, address: Callable[[], int], signature: Any) -> None:
            self._address, self._signature = address, signature

        def __wrapper_address__(self) -> int:
            return self._address()

        def signature(self) -> Any:
            return self._signature

    return Address


def per_call_s(plugin: LawPlugin, te: float, y: float, z: tuple[float, float, float]) -> float:
    """The seconds one call of a fresh instance's ``command`` takes, through the same guard
    the loop calls.

    Args:
        plugin: the plugin, with its values.
        te: the sample period [s] the instance is made for.
        y: the measured position the calls are given [m].
        z: the estimate (z~1, z~2, z3) the calls are given.

    Returns:
        The best of PROBE_ROUNDS rounds of PROBE_CALLS calls, per call [s].

    Raises:
        PluginError: the law refused its parameters or its command raised.
    """
    step = PythonStep(plugin.name, plugin.make(te).command)
    best = math.inf
    k = 0
    for _ in range(PROBE_ROUNDS):
        t0 = time.perf_counter()
        for _ in range(PROBE_CALLS):
            step.guarded(k, y, *z)
            k += 1
        best = min(best, (time.perf_counter() - t0) / PROBE_CALLS)
    step.check()
    return best


def check_realtime(plugin: LawPlugin, te: float, y: float, z: tuple[float, float, float]
                   ) -> None:
    """Refuse a Python law too slow for realtime at ``te`` (:data:`REALTIME_SHARE`).

    Args:
        plugin, te, y, z: as for :func:`per_call_s`.

    Raises:
        PluginError: one line with the measured cost and the budget.
    """
    cost = per_call_s(plugin, te, y, z)
    budget = REALTIME_SHARE * te
    if cost > budget:
        raise PluginError(f"{LAW_KEY} {plugin.name!r}: its Python command takes "
                          f"{cost * 1e6:.1f} us per sample, more than {budget * 1e6:.1f} us "
                          f"({REALTIME_SHARE:.0%} of Te = {te * 1e6:g} us): realtime refused "
                          "before the start (run lockstep, or give the law compiled())")
