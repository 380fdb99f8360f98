"""A co-simulated system as data: FMUs by instance name, and the connections between them."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

from mwip_cosim.master.errors import CosimError, LogRecord
from mwip_cosim.master.instance import Instance


@dataclass(frozen=True)
class Connection:
    """A coupling from one FMU output to another FMU input.

    Attributes
    ----------
    source : str
        ``"instance.variable"`` of an output.
    target : str
        ``"instance.variable"`` of an input.
    """

    source: str
    target: str

    @staticmethod
    def split(ref: str) -> tuple[str, str]:
        """Split ``"instance.variable"`` at the first dot.

        Parameters
        ----------
        ref : str
            The reference.

        Returns
        -------
        tuple of str
            ``(instance, variable)``.
        """
        instance, dot, variable = ref.partition(".")
        if not dot or not instance or not variable:
            raise CosimError(f"{ref!r} is not of the form instance.variable")
        return instance, variable


class Link(NamedTuple):
    """A :class:`Connection` checked against the instances: a Real output into a Real input.

    Attributes
    ----------
    source : str
        Instance of the output.
    source_variable : str
        The output.
    target : str
        Instance of the input.
    target_variable : str
        The input.
    """

    source: str
    source_variable: str
    target: str
    target_variable: str


@dataclass(frozen=True)
class System:
    """FMUs by instance name and the connections between them.

    Attributes
    ----------
    fmus : dict of str to pathlib.Path
        Instance name to FMU file, in instantiation (and result column) order.
    connections : tuple of Connection
        Output-to-input couplings.
    """

    fmus: dict[str, Path]
    connections: tuple[Connection, ...]

    @classmethod
    def of(cls, fmus: Mapping[str, str | Path], connections: Iterable[Connection]) -> System:
        """A system from any mapping of paths and any iterable of connections.

        Parameters
        ----------
        fmus : mapping of str to path
            Instance name to FMU file.
        connections : iterable of Connection
            Output-to-input couplings.

        Returns
        -------
        System
            The system, with :class:`pathlib.Path` files and a tuple of connections.
        """
        return cls({name: Path(path) for name, path in fmus.items()}, tuple(connections))

    def instantiate(self, log: list[LogRecord], logging_on: bool) -> dict[str, Instance]:
        """Instantiate every FMU, in order; if one fails, those before it are freed.

        Parameters
        ----------
        log : list of LogRecord
            Where the FMUs' messages go.
        logging_on : bool
            ``loggingOn`` of fmi2Instantiate.

        Returns
        -------
        dict of str to Instance
            The instances by name; the caller frees them (:meth:`Instance.free`).
        """
        instances: dict[str, Instance] = {}
        try:
            for name, path in self.fmus.items():
                instances[name] = Instance(name, path, log, logging_on)
        except BaseException:
            for inst in instances.values():
                inst.free()
            raise
        return instances

    def links(self, instances: Mapping[str, Instance]) -> list[Link]:
        """Check the connections against the instances, in order.

        Parameters
        ----------
        instances : mapping of str to Instance
            The instantiated FMUs (:meth:`instantiate`).

        Returns
        -------
        list of Link
            One per connection.

        Raises
        ------
        CosimError
            At the first connection with an unknown instance or variable, a source that is not
            an output, a target that is not an input, or a type other than Real; or if an input
            is connected more than once.
        """
        links = []
        for conn in self.connections:
            src, src_var = Connection.split(conn.source)
            dst, dst_var = Connection.split(conn.target)
            for inst in (src, dst):
                if inst not in instances:
                    raise CosimError(f"connection {conn.source} -> {conn.target}: no instance {inst!r}")
            source = instances[src].variable(src_var)
            if source.causality != "output":
                raise CosimError(f"connection source {conn.source} is not an output")
            target = instances[dst].variable(dst_var)
            if target.causality != "input":
                raise CosimError(f"connection target {conn.target} is not an input")
            if source.type != "Real" or target.type != "Real":
                raise CosimError(f"connection {conn.source} -> {conn.target}: only Real connections are supported")
            links.append(Link(src, src_var, dst, dst_var))
        targets = [(link.target, link.target_variable) for link in links]
        if len(set(targets)) != len(targets):
            raise CosimError("an input is connected more than once")
        return links
