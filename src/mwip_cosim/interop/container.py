"""The closed loop as one co-simulation FMU: fmu-manipulation-toolbox's container, built from our SSP.

:func:`export_fmu` writes ``MwipClosedLoop.fmu`` (FMI 2.0 or 3.0): the plant and a controller FMU,
unchanged, inside the toolbox's own C container binary (``fmucontainer``), which loads their binaries
and drives them itself. The container is built from the package of :func:`~.ssp.export_ssp`: its
components and connections, and its one parameter set, which the build applies as the embedded FMUs'
start values (the toolbox's SSP reader takes the structure only). The container exposes, with the
component's name as prefix, so that no two names meet:

- every output of both FMUs (``plant.theta_b``, ``plant.fallen``, ``controller.u`` ...);
- every input no connection feeds (``plant.tau_ext``, the external torque);
- every parameter of both FMUs (``plant.mb``, ``controller.phi`` ...) but those given with ``--set``.
  A ``--set`` value is built in: the toolbox applies it to the embedded FMU as a start value of its own
  configuration, and it writes those over what a host set before ``fmi2SetupExperiment`` (FMI 2.0) or
  ``fmi3EnterInitializationMode`` (FMI 3.0, where a host sets parameters exactly then): as a parameter of
  the container it would silently not be the host's. Every other parameter is the host's to set, in both
  versions, and starts at the embedded FMU's own start value.

The toolbox's modelDescription is finished (its binary reads its own configuration, never that file):
every variable gains the embedded variable's unit, with the embedded FMUs' ``<Unit>`` definitions it
uses; outputs and the toolbox's link variables become ``initial="calculated"`` without a start value,
which is what the toolbox's own ``<InitialUnknowns>`` say (it declared them ``exact``, with the start
values of our FMUs' declarations, and ``fmpy validate`` refuses the contradiction); and the model's
description, author, copyright and license name both parts: our FMUs (MIT) and the toolbox's binary
(BSD-2-Clause, Renault SAS), whose license text is shipped under ``documentation/licenses/``.

The embedded FMUs are stepped one after the other in the SSD's order, the plant first, each on the
other's latest outputs (the toolbox's ``sequential`` mode), at the package's communication step. That
is not our master's exchange: the controller receives the plant's state of ``t_k+1`` before its own
step from ``t_k`` (as :mod:`~.peers`' ``zeroed-inputs`` does), so the container reproduces the paper's
precision, not our bits (``tests/test_container.py`` measures it).
"""

from __future__ import annotations

import importlib.metadata
import logging
import re
import tempfile
import zipfile
from collections.abc import Mapping
from pathlib import Path
from xml.etree import ElementTree as ET

from mwip_cosim.extras import CONTAINER, require_extra
from mwip_cosim.files import atomic_write
from mwip_cosim.master import Connection, CosimError
from mwip_cosim.scenario import PAPER_STEP, PAPER_STOP_TIME, SYSTEM_DESCRIPTION, closed_loop_fmus

#: The FMI versions of the container's interface (the embedded FMUs stay FMI 2.0).
FMI_VERSIONS = (2, 3)

#: The file name ``mwip-cosim export-fmu`` writes by default; its stem is the model identifier.
CONTAINER_FMU = "MwipClosedLoop.fmu"

#: Where the container carries the toolbox's license, under ``documentation/`` (FMI 3.0's place for it).
TOOLBOX_LICENSE = "licenses/fmu-manipulation-toolbox.txt"


class _Records(logging.Handler):
    """The toolbox's log lines during a build: kept, so that a failure is reported in one line."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.messages.append(record.getMessage())

    def last_error(self) -> str:
        return self.messages[-1] if self.messages else "no message"


def container_ports(fmus: Mapping[str, Path], connections: tuple[Connection, ...]) -> dict[str, list[tuple]]:
    """What the container exposes: ``{"output"|"input"|"parameter": [(name, component, variable), ...]}``.

    Parameters
    ----------
    fmus : mapping of str to pathlib.Path
        Component name to FMU file.
    connections : tuple of Connection
        The couplings inside the container; the inputs they feed are not exposed.

    Returns
    -------
    dict
        The exposed name is ``component.variable``.
    """
    from fmpy import read_model_description

    fed = {Connection.split(c.target) for c in connections}
    ports: dict[str, list[tuple]] = {"output": [], "input": [], "parameter": []}
    for component, path in fmus.items():
        for v in read_model_description(str(path)).modelVariables:
            if v.causality in ports and not (v.causality == "input" and (component, v.name) in fed):
                ports[v.causality].append((f"{component}.{v.name}", component, v.name))
    return ports


def _changed_starts(fmus: Mapping[str, Path], values: Mapping[str, object]) -> dict[str, object]:
    """The values of the package's parameter set that differ from the embedded FMUs' own start values."""
    from fmpy import read_model_description

    from mwip_cosim.interop.ssp import typed_value

    starts = {
        f"{component}.{v.name}": typed_value(v.start, v.type, v.name)
        for component, path in fmus.items()
        for v in read_model_description(str(path)).modelVariables
    }
    return {name: value for name, value in values.items() if value != starts[name]}


def _start_text(value: object) -> str:
    """A start value as the toolbox reads it: the shortest text that reads back as the same double."""
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(float(value)) if isinstance(value, float) else str(value)


def _unit_definitions(path: Path) -> dict[str, ET.Element]:
    """The ``<Unit>`` elements of an FMU's modelDescription, whole (base unit, factor, offset, display units)."""
    with zipfile.ZipFile(path) as zf:
        root = ET.fromstring(zf.read("modelDescription.xml"))
    return {unit.get("name"): unit for unit in root.iterfind("UnitDefinitions/Unit")}


def _toolbox_license() -> str:
    """fmu-manipulation-toolbox's license text (BSD-2-Clause: its binary's redistribution needs it)."""
    distribution = importlib.metadata.distribution("fmu_manipulation_toolbox")
    for file in distribution.files or ():
        if file.name.upper().startswith("LICENSE"):
            return file.read_text()
    raise CosimError("fmu-manipulation-toolbox ships no license file: cannot redistribute its binary")


def finish_model_description(xml: bytes, fmus: Mapping[str, Path], ports: Mapping[str, list[tuple]]) -> bytes:
    """The toolbox's modelDescription with units, calculated outputs and our model data (module notes).

    Parameters
    ----------
    xml : bytes
        The container's ``modelDescription.xml`` (FMI 2.0 or 3.0).
    fmus : mapping of str to pathlib.Path
        Component name to embedded FMU file.
    ports : mapping
        :func:`container_ports` of the container.

    Returns
    -------
    bytes
        The finished file.
    """
    from fmpy import read_model_description

    embedded = {component: read_model_description(str(path)) for component, path in fmus.items()}
    variables = {c: {v.name: v for v in md.modelVariables} for c, md in embedded.items()}
    # Exposed ports are ``component.variable``; the toolbox names its link variables ``<file stem>.variable``.
    origin = {name: (c, v) for kind in ports.values() for name, c, v in kind}
    stems = {Path(path).stem.lower(): c for c, path in fmus.items()}
    root = ET.fromstring(xml)
    fmi3 = root.get("fmiVersion", "").startswith("3")
    plant = next(iter(embedded.values()))  # author and license of our FMUs, from their own description
    names = ", ".join(Path(p).name for p in fmus.values())
    root.set("description", f"{SYSTEM_DESCRIPTION}. One FMU: {names} in fmu-manipulation-toolbox's container.")
    root.set("author", f"{plant.author}; the container binary: Renault SAS (fmu-manipulation-toolbox)")
    root.set("copyright", f"{plant.author} (the embedded FMUs); Renault SAS (the container binary)")
    root.set(
        "license",
        f"{plant.license} (the embedded FMUs); BSD-2-Clause (the container binary, fmu-manipulation-toolbox): "
        f"documentation/{TOOLBOX_LICENSE}",
    )
    units: set[str] = set()
    elements = root.find("ModelVariables")
    for element in elements:
        name = element.get("name", "")
        if element.get("causality") == "independent":
            continue
        component, variable = origin.get(name) or (stems.get(name.partition(".")[0]), name.partition(".")[2])
        source = variables.get(component, {}).get(variable)
        if source is None:  # a naming of the toolbox we do not know: fail rather than leave it unfinished
            raise CosimError(f"the container's variable {name!r} is no variable of the embedded FMUs")
        typed = element if fmi3 else next(iter(element))
        unit = source.unit or (source.declaredType.unit if source.declaredType else None)
        if unit:
            typed.set("unit", unit)
            units.add(unit)
        if element.get("causality") in ("output", "local"):
            element.attrib.pop("initial", None)  # calculated, the default of both
            typed.attrib.pop("start", None)
    definitions = ET.Element("UnitDefinitions")
    known = {name: unit for path in fmus.values() for name, unit in _unit_definitions(path).items()}
    for unit in sorted(units):
        definitions.append(known[unit])
    position = list(root).index(root.find("CoSimulation")) + 1
    root.insert(position, definitions)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)


def export_fmu(
    fmus_dir: str | Path,
    out: str | Path = CONTAINER_FMU,
    controller: str = "tsmc-ndo",
    parameters: Mapping[str, object] | None = None,
    step: float = PAPER_STEP,
    fmi: int = 2,
    stop_time: float = PAPER_STOP_TIME,
) -> Path:
    """Write the closed loop as one co-simulation FMU (a container of the plant and the controller).

    Parameters
    ----------
    fmus_dir : str or pathlib.Path
        Directory of the built FMUs.
    out : str or pathlib.Path, optional
        The ``.fmu`` to write (atomically); its stem is the model identifier.
    controller : str, optional
        A key of :data:`~.scenario.CONTROLLERS`.
    parameters : mapping, optional
        Start values ``{"plant.theta_b0": -0.1}``, as for :func:`~.ssp.export_ssp`.
    step : float, optional
        The container's internal communication step [s]; a host's step must be a multiple of it.
    fmi : {2, 3}, optional
        The FMI version of the container's interface.
    stop_time : float, optional
        The default experiment's end time [s].

    Returns
    -------
    pathlib.Path
        The FMU written.

    Raises
    ------
    CosimError
        For a missing FMU, an invalid parameter or step, or a refusal of the toolbox (its message).
    """
    require_extra(CONTAINER, "interop", "mwip-cosim export-fmu (fmu-manipulation-toolbox)")
    from fmu_manipulation_toolbox.assembly import Assembly, AssemblyError
    from fmu_manipulation_toolbox.container.errors import FMUContainerError

    from mwip_cosim.interop.ssp import export_ssp, ssp_parameter_set
    from mwip_cosim.scenario import CLOSED_LOOP

    if fmi not in FMI_VERSIONS:
        raise CosimError(f"--fmi {fmi}: the container's FMI version is 2 or 3")
    out = Path(out)
    if out.suffix != ".fmu" or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", out.stem):
        raise CosimError(f"{out.name}: the container's file must be IDENTIFIER.fmu (its stem is the model identifier)")
    fmus = closed_loop_fmus(fmus_dir, controller)
    with tempfile.TemporaryDirectory(prefix="mwip_container_") as tmp:
        work = Path(tmp)
        ssp = export_ssp(fmus_dir, work / f"{out.stem}.ssp", controller, parameters, stop_time=stop_time, step=step)
        values = {p.name: p.value for p in ssp_parameter_set(ssp).parameters}
        toolbox_log = logging.getLogger("fmu_manipulation_toolbox")
        records = _Records()
        toolbox_log.addHandler(records)
        propagate, toolbox_log.propagate = toolbox_log.propagate, False  # its lines are ours to report
        try:
            assembly = Assembly(ssp.name, fmu_directory=work, default_step_size=step)
            node = assembly.root
            node.sequential = True  # the SSD's order, each FMU on the other's latest outputs
            embedded = dict(zip(fmus, node.fmu_names_list, strict=True))  # the SSD's component order
            for component, name in embedded.items():
                if Path(node.fmu_path(name)).name != fmus[component].name:
                    raise CosimError(f"the toolbox took {node.fmu_path(name)} for {component}")
            ports = container_ports(fmus, CLOSED_LOOP)
            fixed = _changed_starts(fmus, values)
            # The toolbox writes its configured start values at fmi2SetupExperiment and at
            # fmi3EnterInitializationMode (container.c, container_setup_experiment), over what a host set
            # before: a value built in cannot also be a parameter the host sets.
            ports["parameter"] = [p for p in ports["parameter"] if p[0] not in fixed]
            for exposed, component, variable in ports["output"]:
                node.add_output(embedded[component], variable, exposed)
            for exposed, component, variable in ports["input"] + ports["parameter"]:
                node.add_input(exposed, embedded[component], variable)
            for qualified, value in fixed.items():
                component, variable = Connection.split(qualified)
                node.add_start_value(embedded[component], variable, _start_text(value))
            assembly.make_fmu(fmi_version=fmi, filename=out.name)
        except (AssemblyError, FMUContainerError) as exc:
            raise CosimError(f"fmu-manipulation-toolbox: {exc}") from None
        finally:
            toolbox_log.removeHandler(records)
            toolbox_log.propagate = propagate
        built = work / out.name
        if not built.is_file():
            raise CosimError(f"fmu-manipulation-toolbox wrote no {out.name}: {records.last_error()}")
        license_text = _toolbox_license()

        def write(f) -> None:
            with zipfile.ZipFile(built) as zin, zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as zout:
                for item in zin.infolist():
                    data = zin.read(item)
                    if item.filename == "modelDescription.xml":
                        data = finish_model_description(data, fmus, ports)
                    zout.writestr(item, data)
                zout.writestr(f"documentation/{TOOLBOX_LICENSE}", license_text)

        return atomic_write(out, write, binary=True)


__all__ = [
    "CONTAINER_FMU",
    "FMI_VERSIONS",
    "TOOLBOX_LICENSE",
    "container_ports",
    "export_fmu",
    "finish_model_description",
]
