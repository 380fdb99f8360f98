"""FMI variables with units and output dependencies, on top of pythonfmu.

pythonfmu's variables have no ``unit`` attribute and its model description
has neither ``<UnitDefinitions>`` nor output dependencies. The classes here
add the three, and keep the XML valid against the FMI 2.0 schema
(FMI 2.0 spec, section 2.2.2 for units and 2.2.8 for ModelStructure).

Every declaration of the MWIP FMUs gives a variable's description as the
model description shows it, its unit in the trailing brackets
(``"Body mass mb (true value), Table 2 [kg]"``): :func:`unit_of` reads it
from there, so a unit is written once, where a reader sees it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any
from xml.etree.ElementTree import Element, SubElement

from .guard import guard_getter, guard_input
from .pythonfmu_api import Boolean as _Boolean
from .pythonfmu_api import Fmi2Causality, Fmi2Initial, Fmi2Variability
from .pythonfmu_api import Real as _Real

#: SI base-unit exponents of every unit the MWIP FMUs use (FMI 2.0 spec, 2.2.2).
UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "m": {"m": 1},
    "m/s2": {"m": 1, "s": -2},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "kg2.m4/s2": {"kg": 2, "m": 4, "s": -2},
}

#: The units of :data:`mwip.core.params.STATE`.
STATE_UNITS = ("rad", "rad/s", "rad", "rad/s")


def unit_of(description: str) -> str | None:
    """The unit that ends a description in brackets, e.g. ``"N.m"`` of ``"Amplitude ..., eq. (31) [N.m]"``.

    Parameters
    ----------
    description : str
        A variable's description, as in the model description.

    Returns
    -------
    str or None
        The unit; None if the description ends in none (a Boolean).
    """
    head, bracket, unit = description.rpartition(" [")
    return unit[:-1] if bracket and unit.endswith("]") else None


class Real(_Real):
    """A pythonfmu ``Real`` with a unit and, for outputs, its dependencies.

    Parameters
    ----------
    name : str
        Variable name (the paper's symbol, e.g. ``theta_b``).
    unit : str
        A key of :data:`UNITS`.
    depends_on : sequence of str, optional
        For outputs: the names of the inputs this output depends on at the
        same instant (direct feedthrough). An empty sequence declares that
        it depends on none of them.
    **kwargs
        Passed on to :class:`pythonfmu.Real` (causality, variability,
        initial, description, getter, setter, start).
    """

    def __init__(self, name: str, unit: str, depends_on: Sequence[str] | None = None, **kwargs) -> None:
        if unit not in UNITS:
            raise ValueError(f"{name}: unit {unit!r} is not declared in UNITS")
        super().__init__(name, **kwargs)
        self.unit = unit
        self.depends_on = None if depends_on is None else tuple(depends_on)

    def to_xml(self) -> Element:
        """Return the ``<ScalarVariable>`` node with ``unit`` and an exact ``start`` on its ``<Real>``.

        Returns
        -------
        xml.etree.ElementTree.Element
            The node.
        """
        node = super().to_xml()
        real = node.find("Real")
        real.set("unit", self.unit)
        if self.start is not None:
            # pythonfmu writes 16 significant digits, which does not always read back as the
            # same double (pi/18 does not): a master applying the XML start would move the FMU.
            real.set("start", repr(float(self.start)))
        return node


class Boolean(_Boolean):
    """A pythonfmu ``Boolean`` that can declare its output dependencies.

    FMI 2.0 Booleans carry no unit.

    Parameters
    ----------
    name : str
        Variable name.
    depends_on : sequence of str, optional
        As for :class:`Real`.
    **kwargs
        Passed on to :class:`pythonfmu.Boolean`.
    """

    unit = None

    def __init__(self, name: str, depends_on: Sequence[str] | None = None, **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.depends_on = None if depends_on is None else tuple(depends_on)


def unit_definitions(used: set[str]) -> Element:
    """Build ``<UnitDefinitions>`` for the units in ``used``.

    Parameters
    ----------
    used : set of str
        Unit names, keys of :data:`UNITS`.

    Returns
    -------
    xml.etree.ElementTree.Element
        The node, units sorted by name.
    """
    node = Element("UnitDefinitions")
    for name in sorted(used):
        unit = SubElement(node, "Unit", {"name": name})
        SubElement(unit, "BaseUnit", {key: str(value) for key, value in UNITS[name].items()})
    return node


class Variables:
    """Declaration of the FMUs' variables, and the model description with their units (a mixin of the FMUs).

    Mixed into a :class:`pythonfmu.Fmi2Slave`; every variable is a :class:`Real` or a :class:`Boolean`.

    Parameters
    ----------
    **kwargs
        Passed on to :class:`pythonfmu.Fmi2Slave`.
    """

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        #: The values the inputs hold, by position (:meth:`input`); the adapter's, whatever its core does.
        self._inputs: list[float] = []
        #: Value reference to position, of the inputs in :attr:`_inputs` and of the outputs in
        #: :meth:`output_values`: the fast paths of fmi2SetReal / fmi2GetReal (:mod:`.guard`).
        self._input_index: dict[int, int] = {}
        self._output_index: dict[int, int] = {}

    def output_values(self) -> tuple[float, ...]:
        """Every output's value, in the order of declaration: what the core object computes now.

        Subclasses override; may raise (the guarded path of :mod:`.guard` reports it).

        Returns
        -------
        tuple of float
            One value per :meth:`output`.
        """
        raise NotImplementedError

    def set_inputs(self, positions: list[int], values: list[float]) -> None:
        """Hold new input values (already checked finite), then :meth:`inputs_changed`.

        Parameters
        ----------
        positions : list of int
            Positions in :attr:`_inputs`, in the order of :meth:`input`.
        values : list of float
            The values, finite.
        """
        inputs = self._inputs
        for i, value in zip(positions, values):
            inputs[i] = value
        self.inputs_changed(positions, values)

    def inputs_changed(self, positions: list[int], values: list[float]) -> None:
        """The inputs at ``positions`` now hold ``values``; a subclass passes them on to its core object.

        Parameters
        ----------
        positions, values : list
            As for :meth:`set_inputs`.
        """

    def declare(
        self,
        name: str,
        description: str,
        causality: Fmi2Causality,
        variability: Fmi2Variability,
        getter: Callable[[], Any],
        setter: Callable[[Any], None] | None = None,
        **kwargs: Any,
    ) -> int:
        """Register a variable: a :class:`Real` with the unit that ends its description, else a :class:`Boolean`.

        Parameters
        ----------
        name : str
            Variable name.
        description : str
            Description citing the paper, ending in its unit in brackets (a Boolean: none).
        causality : pythonfmu.Fmi2Causality
            Parameter, input or output.
        variability : pythonfmu.Fmi2Variability
            Fixed, continuous or discrete (a Boolean is always discrete: FMI 2.0 has no continuous Boolean).
        getter : callable
            Returns the value.
        setter : callable, optional
            Sets the value (None: an output).
        **kwargs
            ``initial`` and ``depends_on`` (outputs).

        Returns
        -------
        int
            The variable's value reference.
        """
        unit = unit_of(description)
        common = dict(causality=causality, description=description, getter=getter, setter=setter, **kwargs)
        if unit is None:
            var: _Real | _Boolean = Boolean(name, variability=Fmi2Variability.discrete, **common)
        else:
            var = Real(name, unit, variability=variability, **common)
        self.register_variable(var)
        return var.value_reference

    def input(self, name: str, description: str, start: float) -> None:
        """Declare a continuous Real input, the next position of :attr:`_inputs`; a non-finite value is refused.

        Parameters
        ----------
        name : str
            Variable name.
        description : str
            Description citing the paper, ending in its unit in brackets.
        start : float
            The value held until one is set.
        """
        i = len(self._inputs)
        self._inputs.append(float(start))
        getter = lambda: self._inputs[i]  # noqa: E731 - one per variable, made once
        guarded = guard_input(self, name, getter, lambda value: self.set_inputs([i], [value]))
        vr = self.declare(name, description, Fmi2Causality.input, Fmi2Variability.continuous, getter, guarded)
        self._input_index[vr] = i

    def output(
        self,
        name: str,
        description: str,
        depends_on: Sequence[str],
        variability: Fmi2Variability = Fmi2Variability.continuous,
    ) -> None:
        """Declare an output with ``initial="exact"`` and its dependencies: the next value of :meth:`output_values`.

        Parameters
        ----------
        name : str
            Variable name.
        description : str
            Description citing the paper, ending in its unit in brackets; without one, a Boolean.
        depends_on : sequence of str
            Inputs it depends on at the same instant (empty: none).
        variability : pythonfmu.Fmi2Variability, optional
            Continuous (default), or discrete for a Real that changes only at instants (a flag).
        """
        i = len(self._output_index)
        guarded = guard_getter(self, name, lambda: self.output_values()[i])
        vr = self.declare(
            name,
            description,
            Fmi2Causality.output,
            variability,
            guarded,
            initial=Fmi2Initial.exact,
            depends_on=depends_on,
        )
        self._output_index[vr] = i

    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        """Model description with units, ``<UnitDefinitions>`` and dependencies.

        Parameters
        ----------
        model_options : dict, optional
            pythonfmu's capability flags.

        Returns
        -------
        xml.etree.ElementTree.Element
            The ``fmiModelDescription`` root.
        """
        root = super().to_xml(model_options or {})
        variables: list[Any] = list(self.vars.values())
        used = {v.unit for v in variables if v.unit}
        position = list(root).index(root.find("CoSimulation")) + 1
        root.insert(position, unit_definitions(used))
        index = {v.name: i + 1 for i, v in enumerate(variables)}
        for unknown in root.find("ModelStructure/Outputs"):
            var = variables[int(unknown.get("index")) - 1]
            if var.depends_on is not None:
                unknown.set("dependencies", " ".join(str(index[name]) for name in var.depends_on))
        return root
