"""pythonfmu's API as the adapters use it: the one module of :mod:`mwip` that imports pythonfmu.

Run from the sources (the master, the verification, the tests), this is the installed pythonfmu. In an
FMU it is the FMU's own copy: the build bundles pythonfmu's modules beside this file as the subpackage
``mwip_<model>_<tag>.fmi._pythonfmu`` and points the imports below at it (``from pythonfmu`` becomes
``from ._pythonfmu``, :func:`mwip_cosim.build.fmus.vendor_pythonfmu`). Loading an FMU then adds only
modules under the FMU's own name to a Python host: its copy never becomes the host's ``pythonfmu``,
and the host's never serves the FMU.

Every other module imports pythonfmu's names from here, so that the build has one module to point.
The names come from pythonfmu's modules, not from its package: its ``__init__`` imports its builder,
which an FMU does not need (and does not carry).
"""

from __future__ import annotations

from pythonfmu.default_experiment import DefaultExperiment
from pythonfmu.enums import Fmi2Causality, Fmi2Initial, Fmi2Status, Fmi2Variability
from pythonfmu.fmi2slave import Fmi2Slave
from pythonfmu.variables import Boolean, Integer, Real, String

__all__ = [
    "Boolean",
    "DefaultExperiment",
    "Fmi2Causality",
    "Fmi2Initial",
    "Fmi2Slave",
    "Fmi2Status",
    "Fmi2Variability",
    "Integer",
    "Real",
    "String",
]
