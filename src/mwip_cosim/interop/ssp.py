"""The closed loop as an SSP 1.0 package, and its run in fmpy's SSP master.

:func:`export_ssp` writes ``FILE.ssp``: the two FMUs under ``resources/``, a
``SystemStructure.ssd`` with the components, their typed connectors (with
units), the connections of :data:`mwip_cosim.scenario.CLOSED_LOOP`, the
parameter values, the default experiment and the communication step. The
writer knows no component by name: the system is the data of
:mod:`mwip_cosim.scenario`.

The parameter values are **one parameter set for the whole system**,
:data:`PARAMETER_FILE`, named :data:`PARAMETER_SET`, with the components'
hierarchical names (``plant.theta_b0``, ``controller.phi``) and bound at the
system level: the form SSP 1.0 gives for parametrizing a system, so that one
selection applies every value. It states every parameter's value explicitly
and binds the controller's *input start values* to the plant's initial state
(:data:`mwip_cosim.scenario.INPUT_STARTS`), which lets a master that passes
nothing in Initialization Mode start the loop right.

libcosim 0.11 reads parameter bindings on components only (its SSP parser
skips the system's). Each component therefore also carries the same values
inline, with its own variable names, in a set of the same name: one selection
by name applies all of them there too. Where an importer applies both levels,
the values are the same and SSP 1.0 gives the system's precedence.

:func:`simulate_ssp_fmpy` runs the package in :func:`fmpy.ssp.simulate_ssp`,
which differs from our master in three documented ways:

- it is Jacobi: every FMU steps on the inputs of the previous communication
  point, so ``u`` reaches the plant one step later than with our
  Gauss-Seidel exchange (a delay of ``h``, a first-order effect);
- it sets every input to 0.0 before the first ``fmi2DoStep`` (its
  connectors start at 0.0), so the controller's first sample is a zero
  state; its initial values are already fixed by then;
- it applies no parameter binding of the SSD unless given as
  ``parameter_set`` (:func:`ssp_parameter_set` reads :data:`PARAMETER_FILE`
  as ``fmpy.ssp.ssd.read_ssv`` does), and labels each row with the time at the *start* of the
  step whose end values it holds. :func:`simulate_ssp_fmpy` passes the
  package's bindings and relabels the rows with the end of the step.
"""

from __future__ import annotations

import math
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING
from xml.etree import ElementTree as ET

import numpy as np

from mwip_cosim.files import atomic_write
from mwip_cosim.master import Connection, CosimError, CosimResult, parse_bool
from mwip_cosim.scenario import (
    CLOSED_LOOP,
    INPUT_STARTS,
    PAPER_STEP,
    PAPER_STOP_TIME,
    SYSTEM_DESCRIPTION,
    SYSTEM_NAME,
    closed_loop_fmus,
    parameter_problems,
)

if TYPE_CHECKING:
    from fmpy.ssp.ssd import ParameterSet

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
#: The package's one parameter file, bound at the system level (names ``component.variable``).
PARAMETER_FILE = "resources/parameters.ssv"
#: The name of the package's parameter set: the system-level one and each component's inline copy.
PARAMETER_SET = SYSTEM_NAME
for _prefix, _uri in (("ssd", SSD_NS), ("ssc", SSC_NS), ("ssv", SSV_NS), ("osp", OSP_NS)):
    ET.register_namespace(_prefix, _uri)


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _number(value: float) -> str:
    """Shortest text that reads back as the same double."""
    return repr(float(value))


def _units_element(ns: str, units: Mapping[str, dict[str, int]]) -> ET.Element:
    """``<Units>`` with one ``ssc:Unit`` per name, SI base exponents from the FMUs' own definitions."""
    element = ET.Element(_q(ns, "Units"))
    for name in sorted(units):
        unit = ET.SubElement(element, _q(SSC_NS, "Unit"), {"name": name})
        ET.SubElement(unit, _q(SSC_NS, "BaseUnit"), {k: str(v) for k, v in units[name].items()})
    return element


def _fmu_units(model_description) -> dict[str, dict[str, int]]:
    return {
        unit.name: {
            k: getattr(unit.baseUnit, k)
            for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
            if getattr(unit.baseUnit, k, 0)
        }
        for unit in model_description.unitDefinitions
    }


def _parameter_values(
    fmus: Mapping[str, Path], parameters: Mapping[str, object], start_bindings: Sequence[Connection] = ()
) -> dict[str, dict[str, tuple[object, str | None, str]]]:
    """Every bound value per component: ``{component: {variable: (value, unit, type)}}``.

    Parameters take their FMU start values unless overridden; each input named
    as the target of ``start_bindings`` takes the bound value of its source
    parameter, unless set explicitly.
    """
    from fmpy import read_model_description

    values: dict[str, dict[str, tuple[object, str | None, str]]] = {}
    variables = {}
    for name, path in fmus.items():
        md = read_model_description(str(path))
        variables[name] = {v.name: v for v in md.modelVariables}
        values[name] = {
            v.name: (v.start, v.unit or (v.declaredType.unit if v.declaredType else None), v.type)
            for v in md.modelVariables
            if v.causality == "parameter"
        }
    for ref, value in parameters.items():
        instance, var = Connection.split(ref)
        if instance not in values:
            raise CosimError(f"cannot set {ref}: no component {instance!r} (components: {', '.join(values)})")
        if var not in variables[instance]:
            raise CosimError(f"cannot set {ref}: {fmus[instance].name} has no variable {var!r}")
        v = variables[instance][var]
        if v.causality not in ("parameter", "input"):
            raise CosimError(f"cannot set {ref}: it is an {v.causality}, not a parameter or an input")
        values[instance][var] = (value, v.unit, v.type)
    for binding in start_bindings:
        if binding.target not in parameters:
            source, source_var = Connection.split(binding.source)
            target, target_var = Connection.split(binding.target)
            values[target][target_var] = values[source][source_var]
    for component in values.values():
        for var, (value, unit, kind) in component.items():
            component[var] = (typed_value(value, kind, var), unit, kind)
    return values


def typed_value(value: object, kind: str, name: str) -> object:
    """``value`` (SSV or modelDescription text, or a Python value) as the Python value of an FMI ``kind``.

    Parameters
    ----------
    value : object
        The value.
    kind : str
        ``Real``, ``Integer``, ``Boolean`` or ``String``.
    name : str
        The variable, for the message.

    Returns
    -------
    object
        A finite float, an int, a bool or a str.

    Raises
    ------
    CosimError
        If the value is not one of that type.
    """
    try:
        if kind == "Real":
            number = float(value)
            if not math.isfinite(number):
                raise ValueError("not finite")
            return number
        if kind == "Boolean":
            return parse_bool(value)
        if kind == "Integer":
            return int(value)
    except (TypeError, ValueError) as exc:
        raise CosimError(f"{name} = {value!r}: not a valid {kind} ({exc})") from None
    return str(value)


def _parameter_set(name: str, values: Mapping[str, tuple[object, str | None, str]], units: Mapping) -> ET.Element:
    """An ``ssv:ParameterSet`` of ``{variable: (value, unit, type)}``, with the ``<Units>`` it uses."""
    root = ET.Element(_q(SSV_NS, "ParameterSet"), {"version": "1.0", "name": name})
    params = ET.SubElement(root, _q(SSV_NS, "Parameters"))
    used = set()
    for var, (value, unit, kind) in values.items():
        p = ET.SubElement(params, _q(SSV_NS, "Parameter"), {"name": var})
        if kind == "Real":
            attrs = {"value": _number(value)}
            if unit:
                attrs["unit"] = unit
                used.add(unit)
            ET.SubElement(p, _q(SSV_NS, "Real"), attrs)
        elif kind == "Boolean":
            ET.SubElement(p, _q(SSV_NS, "Boolean"), {"value": "true" if value else "false"})
        elif kind == "Integer":
            ET.SubElement(p, _q(SSV_NS, "Integer"), {"value": str(value)})
        else:
            ET.SubElement(p, _q(SSV_NS, "String"), {"value": str(value)})
    if used:
        root.append(_units_element(SSV_NS, {u: units[u] for u in used}))
    return root


def build_ssd(
    fmus: Mapping[str, Path],
    values: Mapping[str, Mapping[str, tuple[object, str | None, str]]],
    connections: tuple[Connection, ...],
    stop_time: float,
    step: float,
    worker_threads: int | None = 0,
    name: str = SYSTEM_NAME,
    description: str = SYSTEM_DESCRIPTION,
    parameter_set: str = PARAMETER_SET,
) -> tuple[bytes, dict[str, bytes]]:
    """The ``SystemStructure.ssd`` text and the ``.ssv`` files it references.

    Parameters
    ----------
    fmus : mapping of str to pathlib.Path
        Component name to FMU file; stored as ``resources/<file name>``.
    values : mapping
        Bound values per component, from :func:`_parameter_values`.
    connections : tuple of Connection
        Output-to-input couplings.
    stop_time : float
        Default experiment end time [s].
    step : float
        Communication step [s], written as the fixed-step master's step size.
    worker_threads : int or None, optional
        libcosim's ``numWorkerThreads`` (0: the calling thread; None: libcosim's default).
    name : str, optional
        The system's name in the SSD.
    description : str, optional
        The system's description in the SSD.
    parameter_set : str, optional
        The name of the parameter set (system level and each component's copy).

    Returns
    -------
    tuple
        ``(ssd_bytes, {PARAMETER_FILE: ssv_bytes})``: the SSD, and the system's parameter set
        (:data:`PARAMETER_SET`, names ``component.variable``) that it binds at the system level. Each
        component also carries its values inline in a set of the same name, for importers that read
        component bindings only (libcosim).
    """
    from fmpy import read_model_description

    root = ET.Element(_q(SSD_NS, "SystemStructureDescription"), {"version": "1.0", "name": name})
    system = ET.SubElement(root, _q(SSD_NS, "System"), {"name": name, "description": description})
    system_bindings = ET.SubElement(system, _q(SSD_NS, "ParameterBindings"))  # before Elements (TElement)
    ET.SubElement(system_bindings, _q(SSD_NS, "ParameterBinding"), {"source": PARAMETER_FILE})
    elements = ET.SubElement(system, _q(SSD_NS, "Elements"))
    descriptions = {name: read_model_description(str(path)) for name, path in fmus.items()}
    units: dict[str, dict[str, int]] = {}
    for md in descriptions.values():
        units.update(_fmu_units(md))
    for component_name, path in fmus.items():
        md = descriptions[component_name]
        component = ET.SubElement(
            elements,
            _q(SSD_NS, "Component"),
            {"name": component_name, "type": "application/x-fmu-sharedlibrary", "source": f"resources/{path.name}"},
        )
        connectors = ET.SubElement(component, _q(SSD_NS, "Connectors"))
        connected = {Connection.split(c.target) for c in connections}
        for v in md.modelVariables:
            # Only connected inputs: fmpy 0.3's get_connections binds an unconnected input
            # connector to the source of the connection found before it (plant.tau_ext would
            # receive controller.u and double the torque).
            unconnected_input = v.causality == "input" and (component_name, v.name) not in connected
            if v.causality not in ("input", "output") or unconnected_input:
                continue
            c = ET.SubElement(connectors, _q(SSD_NS, "Connector"), {"name": v.name, "kind": v.causality})
            if v.description:
                c.set("description", v.description)
            ET.SubElement(c, _q(SSC_NS, v.type), {"unit": v.unit} if v.type == "Real" and v.unit else {})
        # The same values inline, bare names: libcosim 0.11 applies component bindings only.
        bindings = ET.SubElement(component, _q(SSD_NS, "ParameterBindings"))
        binding = ET.SubElement(bindings, _q(SSD_NS, "ParameterBinding"))
        inline = ET.SubElement(binding, _q(SSD_NS, "ParameterValues"))
        inline.append(_parameter_set(parameter_set, values[component_name], units))
    links = ET.SubElement(system, _q(SSD_NS, "Connections"))
    for conn in connections:
        src, src_var = Connection.split(conn.source)
        dst, dst_var = Connection.split(conn.target)
        ET.SubElement(
            links,
            _q(SSD_NS, "Connection"),
            {"startElement": src, "startConnector": src_var, "endElement": dst, "endConnector": dst_var},
        )
    root.append(_units_element(SSD_NS, units))
    experiment = ET.SubElement(
        root, _q(SSD_NS, "DefaultExperiment"), {"startTime": "0.0", "stopTime": _number(stop_time)}
    )
    # SSP 1.0 has no standard place for the step of a fixed-step master. The OSP annotation
    # states it where libcosim reads it (without it libcosim's SSP loader crashes); zero worker
    # threads, because Python FMUs serialise on the GIL and a worker thread costs ~110 us a step.
    annotations = ET.SubElement(experiment, _q(SSD_NS, "Annotations"))
    annotation = ET.SubElement(annotations, _q(SSC_NS, "Annotation"), {"type": "com.opensimulationplatform"})
    algorithm = ET.SubElement(annotation, _q(OSP_NS, "Algorithm"))
    fixed_step = {"baseStepSize": _number(step)}
    if worker_threads is not None:
        fixed_step["numWorkerThreads"] = str(worker_threads)
    ET.SubElement(algorithm, _q(OSP_NS, "FixedStepAlgorithm"), fixed_step)
    ET.indent(root)
    ssd = ET.tostring(root, encoding="utf-8", xml_declaration=True)
    hierarchical = {f"{c}.{var}": value for c in fmus for var, value in values[c].items()}
    ssv = _parameter_set(parameter_set, hierarchical, units)
    ET.indent(ssv)
    return ssd, {PARAMETER_FILE: ET.tostring(ssv, encoding="utf-8", xml_declaration=True)}


def export_ssp(
    fmus_dir: str | Path,
    out: str | Path,
    controller: str = "tsmc-ndo",
    parameters: Mapping[str, object] | None = None,
    stop_time: float = PAPER_STOP_TIME,
    step: float = PAPER_STEP,
) -> Path:
    """Write the closed loop as an SSP 1.0 package.

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory of the built FMUs, copied into the package's ``resources/``.
    out : str or pathlib.Path
        The ``.ssp`` file to write (atomically).
    controller : str, optional
        A key of :data:`~.scenario.CONTROLLERS`.
    parameters : mapping, optional
        Overrides ``{"plant.mb": 300.0}``; the controller's input start values
        follow ``plant.theta_w0 ... plant.omega_b0`` unless set here.
    stop_time : float, optional
        Default experiment end time [s].
    step : float, optional
        Communication step [s].

    Returns
    -------
    pathlib.Path
        The package written.

    Raises
    ------
    CosimError
        If an FMU is missing or a parameter is unknown or invalid.
    """
    if not (math.isfinite(step) and step > 0.0 and math.isfinite(stop_time) and stop_time > 0.0):
        raise CosimError(f"need a positive finite step and stop time, got {step!r} and {stop_time!r}")
    fmus = closed_loop_fmus(fmus_dir, controller)
    for path in fmus.values():
        if not path.is_file():
            raise CosimError(f"{path} not found; build the FMUs first: mwip-cosim build --out {Path(fmus_dir)}")
    values = _parameter_values(fmus, parameters or {}, INPUT_STARTS)
    problems = parameter_problems(fmus, {f"{c}.{v}": val for c, vs in values.items() for v, (val, _, _) in vs.items()})
    if problems:
        raise CosimError("invalid parameters: " + "; ".join(problems))
    ssd, ssv_files = build_ssd(fmus, values, CLOSED_LOOP, stop_time, step)

    def write(f) -> None:
        with zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as zf:
            zf.writestr("SystemStructure.ssd", ssd)
            for name, text in ssv_files.items():
                zf.writestr(name, text)
            for path in fmus.values():
                zf.write(path, f"resources/{path.name}")

    out = atomic_write(out, write, binary=True)
    return out


def ssp_parameter_set(ssp: str | Path) -> ParameterSet:
    """The package's parameter set (:data:`PARAMETER_FILE`) for ``simulate_ssp``, its values typed.

    ``simulate_ssp(ssp, parameter_set=read_ssv(ssp, resource=PARAMETER_FILE))`` is the user's call and
    runs the same: fmpy applies a name ``component.variable`` to that component, and converts Real
    text with ``float``. The values are typed here because fmpy's Boolean conversion of SSV text is
    wrong (the package holds no Boolean).

    Parameters
    ----------
    ssp : str or pathlib.Path
        The package.

    Returns
    -------
    fmpy.ssp.ssd.ParameterSet
        Every value of the system's parameter set, typed.
    """
    from fmpy.ssp.ssd import read_ssv

    parameters = read_ssv(str(ssp), resource=PARAMETER_FILE)
    for p in parameters.parameters:
        p.value = typed_value(p.value, p.type, p.name)
    return parameters


def ssp_named_parameters(ssp: str | Path, name: str = PARAMETER_SET) -> dict[str, object]:
    """The values of the first parameter set called ``name`` in the package, as ``{"plant.mb": 100.0}``.

    What an engine that applies exactly one named parameter set does: it looks for the set on the
    system first, then on each component in order, and applies that one set only (a component's bare
    names take the component's prefix).

    Parameters
    ----------
    ssp : str or pathlib.Path
        The package.
    name : str, optional
        The set's name.

    Returns
    -------
    dict of str to object
        Hierarchical name to typed value.

    Raises
    ------
    CosimError
        If no set of that name is bound anywhere in the SSD.
    """
    from fmpy.ssp.ssd import read_ssd

    system = read_ssd(str(ssp)).system
    owners = [(system, ""), *((c, f"{c.name}.") for c in system.elements)]
    found = []
    for owner, prefix in owners:
        for binding in owner.parameterBindings:
            for values in binding.parameterValues:
                found.append(values.name)
                if values.name == name:
                    return {f"{prefix}{p.name}": typed_value(p.value, p.type, p.name) for p in values.parameters}
    raise CosimError(f"{Path(ssp).name} binds no parameter set named {name!r} (it binds: {', '.join(found) or 'none'})")


def simulate_ssp_named(
    ssp: str | Path, name: str = PARAMETER_SET, stop_time: float | None = None, step: float | None = None
) -> CosimResult:
    """Run the package in our master, applying exactly one named parameter set, as some SSP engines do.

    The components, connections, default experiment and step come from the SSD; the FMUs from its
    resources; the parameters from :func:`ssp_named_parameters` and nothing else.

    Parameters
    ----------
    ssp : str or pathlib.Path
        The package.
    name : str, optional
        The parameter set to apply.
    stop_time : float, optional
        End time [s]; default the SSD's.
    step : float, optional
        Communication step [s]; default the SSD's.

    Returns
    -------
    mwip_cosim.master.CosimResult
        Our master's (Gauss-Seidel) run.
    """
    import tempfile

    from fmpy.ssp.ssd import read_ssd

    from mwip_cosim.master import simulate

    parameters = ssp_named_parameters(ssp, name)
    start, default_stop, default_step = ssp_experiment(ssp)
    system = read_ssd(str(ssp)).system
    connections = [
        Connection(f"{c.startElement}.{c.startConnector}", f"{c.endElement}.{c.endConnector}")
        for c in system.connections
    ]
    with tempfile.TemporaryDirectory(prefix="mwip_ssp_") as tmp:
        with zipfile.ZipFile(ssp) as zf:
            zf.extractall(tmp)
        fmus = {c.name: Path(tmp) / c.source for c in system.elements}
        return simulate(
            fmus,
            connections,
            stop_time=default_stop if stop_time is None else stop_time,
            step_size=default_step if step is None else step,
            start_time=start,
            parameters=parameters,
        )


def ssp_experiment(ssp: str | Path) -> tuple[float, float, float]:
    """``(start_time, stop_time, step)`` stated in the package's SSD.

    Parameters
    ----------
    ssp : str or pathlib.Path
        The package; its step is read from the OSP annotation :func:`export_ssp` writes.

    Returns
    -------
    tuple of float
        Times in seconds.
    """
    with zipfile.ZipFile(ssp) as zf:
        root = ET.fromstring(zf.read("SystemStructure.ssd"))
    experiment = root.find(_q(SSD_NS, "DefaultExperiment"))
    start = float(experiment.get("startTime", 0.0))
    stop = float(experiment.get("stopTime"))
    step = root.find(f".//{{{OSP_NS}}}FixedStepAlgorithm")
    return start, stop, float(step.get("baseStepSize"))


def simulate_ssp_fmpy(
    ssp: str | Path, stop_time: float | None = None, step: float | None = None
) -> dict[str, np.ndarray]:
    """Run the package in :func:`fmpy.ssp.simulate_ssp` with its bindings.

    Parameters
    ----------
    ssp : str or pathlib.Path
        The package.
    stop_time : float, optional
        End time [s]; default the SSD's.
    step : float, optional
        Communication step [s]; default the SSD's.

    Returns
    -------
    dict of str to numpy.ndarray
        ``"time"`` (the communication points ``t_1 ... t_N``: fmpy labels a
        row with the start of the step, the values are from its end) and one
        array per connector, ``"plant.theta_b"`` etc.
    """
    from fmpy.ssp.simulation import simulate_ssp

    start, default_stop, default_step = ssp_experiment(ssp)
    stop_time = default_stop if stop_time is None else stop_time
    step = default_step if step is None else step
    result = simulate_ssp(
        str(ssp), start_time=start, stop_time=stop_time, step_size=step, parameter_set=ssp_parameter_set(ssp)
    )
    # fmpy steps while time < stop_time with a float accumulator: keep the whole steps only.
    n = round((stop_time - start) / step)
    result = result[:n]
    out = {"time": start + step * np.arange(1, len(result) + 1)}
    for name in result.dtype.names[1:]:
        out[name] = np.asarray(result[name], dtype=float)
    return out
