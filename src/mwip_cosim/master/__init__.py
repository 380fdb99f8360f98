"""A fixed-step co-simulation master for FMI 2.0 co-simulation FMUs, on fmpy.

The master is generic: it knows FMUs, variables and connections, nothing of
the MWIP. The connections are data (:class:`Connection`, gathered with the
FMUs in a :class:`System`), turned once into an exchange plan before the step
loop.

Coupling semantics
------------------
Time is ``t_k = t0 + k h``, never accumulated. At each communication point
the master exchanges values, records them, then steps every FMU over
``[t_k, t_k + h)``. Inputs are held over the step (zero-order hold).

``gauss-seidel`` (default)
    The exchange follows the direct-feedthrough order that the FMUs declare
    in ``<ModelStructure>``: an FMU's outputs are read only after the inputs
    they depend on have been set. For the MWIP loop, the plant's outputs at
    ``t_k`` go to the controller, and the controller's ``u``, computed from
    them, goes to the plant for ``[t_k, t_k + h)``.
``jacobi``
    Every output is read before any input is set, so a feedthrough output is
    computed from the inputs of the previous exchange: the controller's ``u``
    lags by one step. This is what simple parallel masters do.

Modules
-------
:mod:`~mwip_cosim.master.system`
    :class:`Connection`, :class:`Link`, :class:`System`: what is simulated.
:mod:`~mwip_cosim.master.instance`
    :class:`Instance`: one instantiated FMU, its bound FMI functions and logger.
:mod:`~mwip_cosim.master.algorithms`
    The exchange order and the planned exchange of a communication point.
:mod:`~mwip_cosim.master.recorder`
    The table the FMUs write into, :class:`CosimResult`, :func:`write_csv`.
:mod:`~mwip_cosim.master.errors`
    :class:`CosimError`, :class:`LogRecord`, the FMI logger.
:mod:`~mwip_cosim.master.simulation`
    :func:`simulate`.
"""

from mwip_cosim.master.algorithms import ALGORITHMS
from mwip_cosim.master.errors import CosimError, LogRecord
from mwip_cosim.master.instance import Instance, parse_bool
from mwip_cosim.master.recorder import CosimResult, write_csv
from mwip_cosim.master.simulation import simulate
from mwip_cosim.master.system import Connection, Link, System

__all__ = [
    "ALGORITHMS",
    "Connection",
    "CosimError",
    "CosimResult",
    "Instance",
    "Link",
    "LogRecord",
    "System",
    "simulate",
    "parse_bool",
    "write_csv",
]
