"""What goes wrong in a co-simulation, and what the FMUs say about it.

:class:`CosimError` stops a run; :class:`LogRecord` is one message an FMU sent through the FMI
logger; :func:`fmi_logger` makes the logger of one instance and :func:`logged_errors` sums up an
instance's errors for a one-line report.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

#: fmi2Status by value.
STATUS = ("OK", "Warning", "Discard", "Error", "Fatal", "Pending")


class CosimError(RuntimeError):
    """A co-simulation stopped: an FMU returned an error status, or the setup is invalid."""


def status_name(status: int) -> str | int:
    """The name of an fmi2Status, or the number itself if it is none.

    Parameters
    ----------
    status : int
        The status an FMI function returned.

    Returns
    -------
    str or int
        ``"OK"`` ... ``"Pending"``, or ``status`` if it is out of range.
    """
    return STATUS[status] if 0 <= status < len(STATUS) else status


@dataclass
class LogRecord:
    """One message an FMU sent through the FMI logger.

    Attributes
    ----------
    instance : str
        Instance name.
    status : int
        fmi2Status of the message (0 OK ... 4 Fatal).
    category : str
        Log category.
    message : str
        The text.
    """

    instance: str
    status: int
    category: str
    message: str

    def __str__(self) -> str:
        return f"[{self.instance}] {status_name(self.status)}: {self.message}"


def fmi_logger(log: list[LogRecord], name: str) -> Callable[..., None]:
    """The FMI logger of one instance: its messages go to ``log``, under the instance's name.

    The message is a printf format; ctypes cannot reach variadic arguments, so it is read as a
    format without arguments: ``%%`` is ``%`` (our runtime sends every ``%`` so).

    Parameters
    ----------
    log : list of LogRecord
        Where the messages go.
    name : str
        The instance name they are filed under (not the FMU's own ``instanceName`` argument,
        so that two masters in one process keep their messages apart).

    Returns
    -------
    callable
        ``logger(env, instance_name, status, category, message)``, to wrap in
        ``fmi2CallbackLoggerTYPE``.
    """

    def logger(env, instance_name, status, category, message) -> None:  # noqa: ARG001 - FMI signature
        log.append(LogRecord(name, status, _text(category), _text(message).replace("%%", "%")))

    return logger


def logged_errors(log: Sequence[LogRecord], name: str) -> str:
    """The first lines of the error messages an instance logged, for a one-line report.

    Parameters
    ----------
    log : sequence of LogRecord
        The messages of a run.
    name : str
        The instance.

    Returns
    -------
    str
        ``": first; second"`` (each distinct line once), or ``""`` if it logged no error.
    """
    lines = [
        r.message.strip().splitlines()[0] for r in log if r.instance == name and r.status > 1 and r.message.strip()
    ]
    return (": " + "; ".join(dict.fromkeys(lines))) if lines else ""


def _text(value: bytes | None) -> str:
    return "" if value is None else value.decode(errors="replace")
