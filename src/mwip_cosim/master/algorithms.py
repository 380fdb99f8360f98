"""The exchange at a communication point: its order, and its plan of FMI calls.

``gauss-seidel`` follows the direct-feedthrough order the FMUs declare: an FMU's outputs are read
only after the inputs they depend on have been set. ``jacobi`` reads every output before it sets
any input. Either way the exchange is planned once, before the step loop, as a list of
:class:`Transfer`: one FMI array call each, between an instance and a row of the
:class:`~mwip_cosim.master.recorder.Recorder` table, which :func:`exchange` runs at every step.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import numpy as np

from mwip_cosim.master.errors import CosimError
from mwip_cosim.master.instance import Instance
from mwip_cosim.master.recorder import Recorder
from mwip_cosim.master.system import Link

ALGORITHMS = ("gauss-seidel", "jacobi")


class Transfer(NamedTuple):
    """One FMI array call of an exchange: values between an instance and a table row.

    Attributes
    ----------
    call : callable
        ``call(component, value_references, count, address) -> status``: a raw function of the
        instance (:attr:`Instance.raw_get_real`, ...) or a :class:`Gather`.
    component : int
        The instance's fmi2Component.
    value_references : ctypes array of c_uint
        The variables.
    count : int
        How many.
    offset : int
        Byte offset of the values from the row's address.
    instance : Instance
        The instance, for an error report.
    function : str
        The FMI function, for an error report.
    """

    call: Callable[[int, ctypes.Array, int, int], int]
    component: int
    value_references: ctypes.Array
    count: int
    offset: int
    instance: Instance
    function: str


class Gather:
    """fmi2SetReal of inputs whose sources are not side by side in the row: gathered first.

    Called as a :class:`Transfer` call with offset 0, so with the row's own address.

    Parameters
    ----------
    instance : Instance
        The instance whose inputs these are.
    recorder : Recorder
        The table the sources are read from.
    columns : sequence of int
        The sources' columns in :attr:`Recorder.reals`, in the order of the value references.
    """

    def __init__(self, instance: Instance, recorder: Recorder, columns: Sequence[int]) -> None:
        self.set_real = instance.raw_set_real
        self.reals, self.base, self.stride = recorder.reals, recorder.base, recorder.stride
        self.columns = np.array(columns, dtype=np.intp)
        self.buffer = np.empty(len(columns))
        self.address = self.buffer.ctypes.data

    def __call__(self, component: int, value_references: ctypes.Array, count: int, row: int) -> int:
        """Copy the sources of the row into the buffer, then set the inputs from it.

        Parameters
        ----------
        component : int
            The fmi2Component.
        value_references : ctypes array of c_uint
            The inputs.
        count : int
            How many.
        row : int
            Address of the current row.

        Returns
        -------
        int
            The status of fmi2SetReal.
        """
        np.take(self.reals[(row - self.base) // self.stride], self.columns, out=self.buffer)  # no temporary
        return self.set_real(component, value_references, count, self.address)


def exchange(transfers: Sequence[Transfer], row: int, t: float) -> None:
    """Run a planned exchange on one row of the table (the inner loop: kept to one call per transfer).

    Parameters
    ----------
    transfers : sequence of Transfer
        The plan (:func:`plan_exchange`).
    row : int
        Address of the row of the communication point.
    t : float
        The communication point [s], for an error report.

    Raises
    ------
    CosimError
        At the first call that returns an error status.
    """
    for call, component, value_references, count, offset, instance, function in transfers:
        status = call(component, value_references, count, row + offset)
        if status > 1:
            instance.check(status, function, t)


def exchange_order(instances: Mapping[str, Instance], links: Sequence[Link]) -> list[str]:
    """Order the instances so that feedthrough outputs are read after their inputs are set.

    Parameters
    ----------
    instances : mapping of str to Instance
        The instances, whose :attr:`Instance.feedthrough` gives the graph's edges.
    links : sequence of Link
        The connections: an edge from source to target where the target input feeds through.

    Returns
    -------
    list of str
        Instance names, a topological order of the feedthrough graph (ties: instance order).

    Raises
    ------
    CosimError
        If the feedthrough graph has a cycle (an algebraic loop).
    """
    edges: dict[str, set[str]] = {name: set() for name in instances}
    for link in links:
        if any(link.target_variable in deps for deps in instances[link.target].feedthrough.values()):
            edges[link.source].add(link.target)
    order: list[str] = []
    state: dict[str, int] = {}

    def visit(node: str, path: list[str]) -> None:
        if state.get(node) == 2:
            return
        if state.get(node) == 1:
            raise CosimError(f"algebraic loop through direct feedthrough: {' -> '.join([*path, node])}")
        state[node] = 1
        for succ in sorted(edges[node]):
            visit(succ, [*path, node])
        state[node] = 2
        order.append(node)

    for name in instances:
        visit(name, [])
    return order[::-1]


def plan_exchange(
    instances: Mapping[str, Instance], links: Sequence[Link], order: Sequence[str], algorithm: str, recorder: Recorder
) -> list[Transfer]:
    """Plan the exchange of a communication point as FMI calls on a row of the table.

    Per instance in ``order``: the inputs whose source comes earlier in the order (Gauss-Seidel
    only), then its outputs; after every instance, the remaining inputs (all of them for Jacobi).
    The topological order guarantees that an input set last feeds no feedthrough output.

    Parameters
    ----------
    instances : mapping of str to Instance
        The instances whose functions the transfers call.
    links : sequence of Link
        The connections, each one value of an input transfer.
    order : sequence of str
        Exchange order (:func:`exchange_order`, or the instance order for Jacobi).
    algorithm : {"gauss-seidel", "jacobi"}
        The exchange scheme.
    recorder : Recorder
        The table the values live in.

    Returns
    -------
    list of Transfer
        The calls, in order.
    """
    position = {name: i for i, name in enumerate(order)}
    early: dict[str, list[Link]] = {name: [] for name in order}
    late: dict[str, list[Link]] = {name: [] for name in order}
    for link in links:
        before = algorithm == "gauss-seidel" and position[link.source] < position[link.target]
        (early if before else late)[link.target].append(link)
    transfers: list[Transfer] = []
    for name in order:
        transfers += _set_inputs(instances[name], early[name], recorder)
        transfers += _get_outputs(instances[name], recorder)
    for name in order:
        transfers += _set_inputs(instances[name], late[name], recorder)
    return transfers


def _set_inputs(inst: Instance, links: Sequence[Link], recorder: Recorder) -> list[Transfer]:
    """One fmi2SetReal of an instance's inputs, from their sources' columns of the row (or none)."""
    if not links:
        return []
    # By source column (stable: an output feeding two inputs keeps the connection order).
    pairs = sorted(
        ((recorder.column(link.source, link.source_variable), inst.variable(link.target_variable)) for link in links),
        key=lambda pair: pair[0],
    )
    columns = [column for column, _ in pairs]
    vrs = (ctypes.c_uint * len(pairs))(*[v.valueReference for _, v in pairs])
    if columns == list(range(columns[0], columns[0] + len(columns))):
        call, offset = inst.raw_set_real, recorder.real_offset(columns[0])
    else:
        call, offset = Gather(inst, recorder, columns), 0
    return [Transfer(call, inst.component, vrs, len(columns), offset, inst, "fmi2SetReal")]


def _get_outputs(inst: Instance, recorder: Recorder) -> list[Transfer]:
    """fmi2GetReal and fmi2GetBoolean of all of an instance's outputs, into its columns of the row."""
    calls = (
        (inst.raw_get_real, inst.out_real_vr, False, "fmi2GetReal"),
        (inst.raw_get_boolean, inst.out_bool_vr, True, "fmi2GetBoolean"),
    )
    return [
        Transfer(call, inst.component, vrs, len(vrs), recorder.outputs_offset(inst.name, boolean), inst, function)
        for call, vrs, boolean, function in calls
        if len(vrs)
    ]
