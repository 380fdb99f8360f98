"""FMI variables with units and output dependencies, on top of pythonfmu.

pythonfmu's variables have no ``unit`` attribute and its model description
has neither ``<UnitDefinitions>`` nor output dependencies. The classes here
add the three, and keep the XML valid against the FMI 2.0 schema
(FMI 2.0 spec, section 2.2.2 for units and 2.2.8 for ModelStructure).
"""

from __future__ import annotations

from collections.abc import Sequence
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Boolean as _Boolean
from pythonfmu import Real as _Real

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
