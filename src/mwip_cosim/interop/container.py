"""The closed loop as one co-simulation FMU: fmu-manipulation-toolbox's container, built from our SSP.

:func:`export_fmu` writes ``MwipClosedLoop.fmu`` (FMI 2.0 or 3.0): the plant and a controller FMU,
unchanged, inside the toolbox's own C container binary (``fmucontainer``), which loads their binaries
and drives them itself. The container is built from the package of :func:`~.ssp.export_ssp`: its
components and connections, and its one parameter set, which the build applies as the embedded FMUs'
start values (the toolbox's SSP reader takes the structure only). The container exposes, with the
component's name as prefix, so that no two names meet:

- every output of both FMUs (``plant.theta_b``, ``plant.fallen``, ``controller.u`` ...);
- every input no connection feeds (``plant.tau_ext``, the external torque);
- every parameter of both FMUs (``plant.mb``, ``controller.phi`` ...), whose start values are the
  package's, ``--set`` values included. The toolbox applies a value that differs from an embedded FMU's
  own start value as a start value of its configuration. In FMI 2.0 the host may still set it; in an
  FMI 3.0 container it would not take effect (the toolbox writes its start values over the host's at
  ``fmi3EnterInitializationMode``), so the parameters given with ``--set`` are fixed there and not
  exposed.

The toolbox's modelDescription is finished in three ways (its binary reads its own configuration,
never that file): every variable gains the embedded variable's unit, with the ``<UnitDefinitions>``
they use; outputs and the toolbox's link variables are ``initial="calculated"`` without a start
value, since their values at initialization are the embedded FMUs' (the toolbox declares them
``exact`` with the embedded start values, which a ``--set plant.theta_b0`` contradicts, and lists them
among the initial unknowns as well, which ``fmpy validate`` refuses); the model's description,
author and license are ours instead of the toolbox's placeholders.

The embedded FMUs are stepped one after the other in the SSD's order, the plant first, each on the
other's latest outputs (the toolbox's ``sequential`` mode), at the package's communication step. That
is not our master's exchange: the controller receives the plant's state of ``t_k+1`` before its own
step from ``t_k`` (as :mod:`~.peers`' ``zeroed-inputs`` does), so the container reproduces the paper's
precision, not our bits (``tests/test_container.py`` measures it).
"""

from __future__ import annotations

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


def _changed_starts(fmus: Mapping[str, Path], values: Mapping[str, object]) -> dict[str, float]:
    """The values of the package's parameter set that differ from the embedded FMUs' own start values."""
    from fmpy import read_model_description

    starts = {
        f"{component}.{v.name}": v.start
        for component, path in fmus.items()
        for v in read_model_description(str(path)).modelVariables
    }
    return {name: float(value) for name, value in values.items() if float(value) != float(starts[name])}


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
    plant = next(iter(embedded.values()))
    names = ", ".join(Path(p).name for p in fmus.values())
    root.set("description", f"{SYSTEM_DESCRIPTION} One FMU: {names} in fmu-manipulation-toolbox's container.")
    for attribute in ("author", "license", "copyright"):
        value = getattr(plant, attribute, None)
        if value:
            root.set(attribute, value)
        elif attribute in root.attrib:
            del root.attrib[attribute]
    units: set[str] = set()
    elements = root.find("ModelVariables")
    for element in elements:
        name = element.get("name", "")
        component, variable = origin.get(name) or (stems.get(name.partition(".")[0]), name.partition(".")[2])
        source = variables.get(component, {}).get(variable)
        if source is None:
            continue
        typed = element if fmi3 else next(iter(element))
        unit = source.unit or (source.declaredType.unit if source.declaredType else None)
        if unit:
            typed.set("unit", unit)
            units.add(unit)
        if element.get("causality") in ("output", "local"):
            element.attrib.pop("initial", None)  # calculated, the default of both
            typed.attrib.pop("start", None)
    definitions = ET.Element("UnitDefinitions")
    known = {u.name: u for md in embedded.values() for u in md.unitDefinitions}
    for unit in sorted(units):
        base = known[unit].baseUnit
        exponents = {
            k: str(getattr(base, k)) for k in ("kg", "m", "s", "A", "K", "mol", "cd", "rad") if getattr(base, k, 0)
        }
        ET.SubElement(ET.SubElement(definitions, "Unit", {"name": unit}), "BaseUnit", exponents)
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
    from fmpy.ssp.ssd import read_ssv
    from fmu_manipulation_toolbox.assembly import Assembly, AssemblyError
    from fmu_manipulation_toolbox.container.errors import FMUContainerError

    from mwip_cosim.interop.ssp import PARAMETER_FILE, export_ssp
    from mwip_cosim.scenario import CLOSED_LOOP

    if fmi not in FMI_VERSIONS:
        raise CosimError(f"--fmi {fmi}: the container's FMI version is 2 or 3")
    out = Path(out)
    if out.suffix != ".fmu" or not out.stem.isidentifier():
        raise CosimError(f"{out.name}: the container's file must be IDENTIFIER.fmu (its stem is the model identifier)")
    fmus = closed_loop_fmus(fmus_dir, controller)
    with tempfile.TemporaryDirectory(prefix="mwip_container_") as tmp:
        work = Path(tmp)
        ssp = export_ssp(fmus_dir, work / f"{out.stem}.ssp", controller, parameters, stop_time=stop_time, step=step)
        values = {p.name: p.value for p in read_ssv(str(ssp), resource=PARAMETER_FILE).parameters}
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
            if fmi == 3:
                # fmu-manipulation-toolbox 2.0's fmi3EnterInitializationMode writes its configured start values
                # over what the host set since instantiation (container.c, container_setup_experiment): a value
                # fixed at build time cannot be the host's, so it is no parameter of an FMI 3.0 container.
                ports["parameter"] = [p for p in ports["parameter"] if p[0] not in fixed]
            for exposed, component, variable in ports["output"]:
                node.add_output(embedded[component], variable, exposed)
            for exposed, component, variable in ports["input"] + ports["parameter"]:
                node.add_input(exposed, embedded[component], variable)
            for qualified, value in fixed.items():
                component, variable = Connection.split(qualified)
                node.add_start_value(embedded[component], variable, repr(value))
            assembly.make_fmu(fmi_version=fmi, filename=out.name)
        except (AssemblyError, FMUContainerError) as exc:
            raise CosimError(f"fmucontainer: {exc}") from None
        built = work / out.name
        if not built.is_file():
            raise CosimError(f"fmucontainer wrote no {out.name} (see its log above)")

        def write(f) -> None:
            with zipfile.ZipFile(built) as zin, zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED) as zout:
                for item in zin.infolist():
                    data = zin.read(item)
                    if item.filename == "modelDescription.xml":
                        data = finish_model_description(data, fmus, ports)
                    zout.writestr(item, data)

        return atomic_write(out, write, binary=True)


__all__ = ["CONTAINER_FMU", "FMI_VERSIONS", "container_ports", "export_fmu", "finish_model_description"]
