"""The closed loop as an SSP 1.0 package, and its run in fmpy's SSP master.

:func:`export_ssp` writes ``FILE.ssp``: the two FMUs under ``resources/``, a
``SystemStructure.ssd`` with the components, their typed connectors (with
units), the connections of :data:`mwip_cosim.scenario.CLOSED_LOOP`, one parameter
binding per component (``resources/<component>.ssv``), the default experiment
and the communication step. The writer knows no component by name: the system
is the data of :mod:`mwip_cosim.scenario`.

The bindings state every parameter's value explicitly, and bind the
controller's *input start values* to the plant's initial state
(:data:`mwip_cosim.scenario.INPUT_STARTS`). That is what
lets a master that passes nothing in Initialization Mode start the loop
right: the controller fixes its initial values (the cubic (33), ``z(0)``)
from its inputs at ``fmi2ExitInitializationMode``.

:func:`simulate_ssp_fmpy` runs the package in :func:`fmpy.ssp.simulate_ssp`,
which differs from our master in three documented ways:

- it is Jacobi: every FMU steps on the inputs of the previous communication
  point, so ``u`` reaches the plant one step later than with our
  Gauss-Seidel exchange (a delay of ``h``, a first-order effect);
- it sets every input to 0.0 before the first ``fmi2DoStep`` (its
  connectors start at 0.0), so the controller's first sample is a zero
  state; its initial values are already fixed by then;
- it applies no parameter binding of the SSD unless given as
  ``parameter_set``, and labels each row with the time at the *start* of the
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
from mwip_cosim.master import Connection, CosimError, parse_bool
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
            component[var] = (_typed(value, kind, var), unit, kind)
    return values


def _typed(value: object, kind: str, name: str) -> object:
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


def _ssv(component: str, values: Mapping[str, tuple[object, str | None, str]], units: Mapping) -> bytes:
    root = ET.Element(_q(SSV_NS, "ParameterSet"), {"version": "1.0", "name": component})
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
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def build_ssd(
    fmus: Mapping[str, Path],
    values: Mapping[str, Mapping[str, tuple[object, str | None, str]]],
    connections: tuple[Connection, ...],
    stop_time: float,
    step: float,
    worker_threads: int | None = 0,
    name: str = SYSTEM_NAME,
    description: str = SYSTEM_DESCRIPTION,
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

    Returns
    -------
    tuple
        ``(ssd_bytes, {"resources/<component>.ssv": ssv_bytes})``.
    """
    from fmpy import read_model_description

    root = ET.Element(_q(SSD_NS, "SystemStructureDescription"), {"version": "1.0", "name": name})
    system = ET.SubElement(root, _q(SSD_NS, "System"), {"name": name, "description": description})
    elements = ET.SubElement(system, _q(SSD_NS, "Elements"))
    units: dict[str, dict[str, int]] = {}
    ssv_files = {}
    for component_name, path in fmus.items():
        md = read_model_description(str(path))
        units.update(_fmu_units(md))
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
        ssv_name = f"resources/{component_name}.ssv"
        bindings = ET.SubElement(component, _q(SSD_NS, "ParameterBindings"))
        ET.SubElement(bindings, _q(SSD_NS, "ParameterBinding"), {"source": ssv_name})
        ssv_files[ssv_name] = values[component_name]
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
    return ssd, {ssv: _ssv(ssv.split("/")[-1][:-4], vals, units) for ssv, vals in ssv_files.items()}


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
    """The package's parameter bindings as one :class:`fmpy.ssp.ssd.ParameterSet` for ``simulate_ssp``.

    fmpy reads the bindings but does not apply them; ``simulate_ssp`` applies
    only a ``parameter_set`` it is given, with names ``component.variable``
    and Python values (its Boolean conversion of SSV text is wrong).

    Parameters
    ----------
    ssp : str or pathlib.Path
        The package.

    Returns
    -------
    fmpy.ssp.ssd.ParameterSet
        Every bound value, typed.
    """
    from fmpy.ssp.ssd import Parameter, ParameterSet, read_ssd

    ssd = read_ssd(str(ssp))
    merged = ParameterSet(name="bindings")
    for component in ssd.system.elements:
        for binding in component.parameterBindings:
            for values in binding.parameterValues:
                for p in values.parameters:
                    name = f"{component.name}.{p.name}"
                    value = _typed(p.value, p.type, name)
                    merged.parameters.append(Parameter(name=name, type=p.type, value=value, unit=p.unit))
    return merged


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
