"""Variants of the verification: FMU parameters other than the start values (``verify --set``).

A variant is a set of ``COMPONENT.NAME=VALUE`` changes to the parameters of ``MwipPlant.fmu``
(``plant.``) and ``TsmcNdoController.fmu`` (``controller.``), the same syntax as ``export-ssp --set``.
The names and start values are read from the FMU adapters' own declarations
(:attr:`mwip.fmi.parameters.ParameterStore.parameter_groups`), and a variant is checked by the same
:mod:`mwip.core.validation` the FMUs run at ``fmi2ExitInitializationMode``, so a value the FMUs would
refuse is refused here first.

Each check takes what it needs from a :class:`Variant` through a view restricted to the inputs it declares
(:meth:`Variant.view`): an undeclared read raises, so the dependency table of the report
(:meth:`Variant.depends_on`) is the one the checks actually have.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from mwip.core import MwipParams, TsmcNdoGains
from mwip.core.params import STATE
from mwip.core.validation import nominal_model, plant_problems, tsmc_ndo_problems
from mwip.fmi.parameters import start_values
from mwip.fmi.plant import MwipPlant
from mwip.fmi.tsmc_ndo import TsmcNdoController
from mwip_cosim.scenario.box import BODY, UncertaintyBox


def _declared(cls: type) -> dict[str, float]:
    out: dict[str, float] = {}
    for start, descriptions in cls.parameter_groups:
        values = start_values(start)
        out.update({name: float(values[name]) for name in descriptions})
    return out


#: Every parameter a variant may set, with the FMU's start value, by ``component.name``.
DEFAULTS: Mapping[str, float] = MappingProxyType(
    {f"plant.{k}": v for k, v in _declared(MwipPlant).items()}
    | {f"controller.{k}": v for k, v in _declared(TsmcNdoController).items()}
)

_NOMINAL = ("mw", "Iw", "r", "mb", "Ib", "l", "g")
#: What the box's FMU runs sample (:func:`verification.fmu_box.run_parameters`) whatever a variant sets.
_SAMPLED = frozenset({"plant.theta_b0", "plant.omega_b0", *(f"plant.{n}" for n in BODY)})

#: The inputs a check may read (:meth:`Variant.view`), and the FMU parameters each is made of. ``box`` is
#: the body-parameter box: the default one is drawn around the plant's and the controller's bodies, so it
#: depends on them; a box given with ``--box`` depends on no parameter.
INPUTS: Mapping[str, tuple[str, ...]] = MappingProxyType(
    {
        "plant": tuple(f"plant.{n}" for n in MwipParams.__dataclass_fields__),
        "x0": tuple(f"plant.{n}0" for n in STATE),
        "disturbance": ("plant.tau_ex_amplitude", "plant.tau_ex_omega", "plant.tau_ex_phase"),
        "max_substep": ("plant.max_substep",),
        "nominal": tuple(f"controller.{n}" for n in _NOMINAL),
        "X": ("controller.c1", "controller.c2", "controller.c3", "controller.c4"),
        "gains": tuple(f"controller.{n}" for n in TsmcNdoGains.__dataclass_fields__),
        "box": tuple(f"{c}.{n}" for c in ("plant", "controller") for n in BODY),
        # The FMU runs take every parameter; the box's runs sample the plant's body, initial angle and rate themselves.
        "fmu_parameters": tuple(DEFAULTS),
        "box_fmu_parameters": tuple(k for k in DEFAULTS if k not in _SAMPLED),
    }
)


@dataclass(frozen=True)
class Variant:
    """FMU parameters for the verification: the start values, with the changes of ``verify --set``.

    Build one with :meth:`parse`. The default (no change) is the paper's setting.

    Attributes
    ----------
    changes : mapping of str to float
        The parameters set, by ``component.name``, e.g. ``{"controller.gamma": 5.0}``.
    explicit_box : UncertaintyBox or None
        The box given with ``verify --box``; None: the default box around the variant's bodies.
    """

    changes: Mapping[str, float] = field(default_factory=dict)
    explicit_box: UncertaintyBox | None = None

    @classmethod
    def parse(cls, items: Mapping[str, object] | None = None, box: UncertaintyBox | None = None) -> Variant:
        """Check and convert ``{"plant.mb": "300"}``: known names, finite numbers, values the FMUs accept.

        Parameters
        ----------
        items : mapping, optional
            Values by ``component.name`` (strings as given on the command line, or numbers).
        box : UncertaintyBox, optional
            The box given with ``--box``.

        Returns
        -------
        Variant
            The variant.

        Raises
        ------
        ValueError
            For an unknown name, a value that is no finite number, or values the FMU would refuse (the
            message lists the FMU's own problems).
        """
        changes: dict[str, float] = {}
        for ref, value in (items or {}).items():
            if ref not in DEFAULTS:
                component = ref.partition(".")[0]
                names = sorted(k.partition(".")[2] for k in DEFAULTS if k.startswith(f"{component}."))
                known = f"{component}'s parameters are {', '.join(names)}" if names else "components: plant, controller"
                raise ValueError(f"--set {ref}: not a parameter of the verified FMUs ({known})")
            try:
                number = float(value)  # type: ignore[arg-type]
            except (TypeError, ValueError):
                raise ValueError(f"--set {ref}={value}: not a number") from None
            if not math.isfinite(number):
                raise ValueError(f"--set {ref}={value}: not a finite number")
            changes[ref] = number
        variant = cls(MappingProxyType(changes), box)
        problems = [f"plant: {p}" for p in plant_problems(variant._component("plant"))]
        problems += [f"controller: {p}" for p in tsmc_ndo_problems(variant._component("controller"))]
        if problems:
            raise ValueError("--set: the FMUs would refuse these values: " + "; ".join(problems))
        return variant

    def _component(self, component: str) -> dict[str, float]:
        prefix = f"{component}."
        return {k[len(prefix) :]: v for k, v in self.parameters.items() if k.startswith(prefix)}

    @property
    def parameters(self) -> dict[str, float]:
        """Every parameter of both FMUs, the changes applied, by ``component.name``."""
        return {**DEFAULTS, **self.changes}

    @property
    def fmu_parameters(self) -> dict[str, float]:
        """What a co-simulation sets on top of the FMUs' start values: the changes."""
        return dict(self.changes)

    @property
    def box_fmu_parameters(self) -> dict[str, float]:
        """The changes under the box's samples (:func:`verification.fmu_box.run_parameters`): all but the sampled."""
        return {k: v for k, v in self.changes.items() if k not in _SAMPLED}

    @property
    def plant(self) -> MwipParams:
        """The true plant (``plant.mw`` ... ``plant.g``)."""
        p = self._component("plant")
        return MwipParams(**{n: p[n] for n in MwipParams.__dataclass_fields__})

    @property
    def nominal(self) -> MwipParams:
        """The controller's model (``controller.mw`` ... ``controller.g``; no friction, eq. 8)."""
        return nominal_model(self._component("controller"))

    @property
    def gains(self) -> TsmcNdoGains:
        """The TSMC-NDO's design parameters (``controller.gamma`` ... ``controller.Tf``, Table 3)."""
        p = self._component("controller")
        return TsmcNdoGains(**{n: p[n] for n in TsmcNdoGains.__dataclass_fields__})

    @property
    def X(self) -> tuple[float, float, float, float]:
        """The observer gain ``(c1, c2, c3, c4)`` of eq. (15)."""
        return self.gains.X

    @property
    def x0(self) -> tuple[float, float, float, float]:
        """The initial state ``x(0)`` (``plant.theta_w0`` ... ``plant.omega_b0``)."""
        p = self._component("plant")
        return tuple(p[f"{n}0"] for n in STATE)  # type: ignore[return-value]

    @property
    def disturbance(self) -> tuple[float, float, float]:
        """``(amplitude, omega, phase)`` of eq. (31)."""
        p = self._component("plant")
        return (p["tau_ex_amplitude"], p["tau_ex_omega"], p["tau_ex_phase"])

    @property
    def max_substep(self) -> float:
        """The plant's largest RK4 substep [s]."""
        return self.parameters["plant.max_substep"]

    @property
    def box(self) -> UncertaintyBox:
        """The body-parameter box: ``--box`` as given, else nominal to true widened by 20 %."""
        return self.explicit_box or UncertaintyBox.default(nominal=self.nominal, true=self.plant)

    def depends_on(self, inputs: Iterable[str]) -> list[str]:
        """The FMU parameters a check that reads ``inputs`` depends on, in declaration order.

        Parameters
        ----------
        inputs : iterable of str
            Keys of :data:`INPUTS`.

        Returns
        -------
        list of str
            ``component.name``; a box given with ``--box`` adds none.
        """
        names: set[str] = set()
        for name in inputs:
            if name == "box" and self.explicit_box is not None:
                continue
            names.update(INPUTS[name])
        return [k for k in DEFAULTS if k in names]

    def view(self, inputs: Iterable[str]) -> VariantView:
        """This variant restricted to ``inputs``: reading anything else raises.

        Parameters
        ----------
        inputs : iterable of str
            Keys of :data:`INPUTS`.

        Returns
        -------
        VariantView
            The view.
        """
        return VariantView(self, frozenset(inputs))

    def as_dict(self) -> dict[str, Any]:
        """For ``summary.json``: the changes and the box they apply to."""
        return {"set": dict(self.changes), "box_given": self.explicit_box is not None}

    def set_arguments(self) -> list[str]:
        """The ``--set`` arguments that give this variant, for a reproduction command."""
        return [f"--set {k}={v!r}" for k, v in self.changes.items()]


class VariantView:
    """A :class:`Variant` that gives only the inputs a check declared (:meth:`Variant.view`).

    Parameters
    ----------
    variant : Variant
        The variant.
    inputs : frozenset of str
        Keys of :data:`INPUTS` the check may read.
    """

    def __init__(self, variant: Variant, inputs: frozenset[str]) -> None:
        unknown = inputs - set(INPUTS)
        if unknown:
            raise ValueError(f"unknown variant input(s): {', '.join(sorted(unknown))}")
        self._variant, self._inputs = variant, inputs

    def __getattr__(self, name: str) -> Any:
        if name in INPUTS:
            if name not in self._inputs:
                raise AttributeError(
                    f"this check declared the inputs {sorted(self._inputs)} and read {name!r}: "
                    "declare it, so that the report's dependency table says so"
                )
            return getattr(self._variant, name)
        raise AttributeError(name)


PAPER_VARIANT = Variant()

__all__ = ["DEFAULTS", "INPUTS", "PAPER_VARIANT", "Variant", "VariantView"]
