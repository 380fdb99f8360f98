"""One instantiated FMI 2.0 co-simulation FMU, on fmpy, ready for a fast stepping loop."""

from __future__ import annotations

import ctypes
import shutil
from pathlib import Path

from mwip_cosim.master.errors import CosimError, LogRecord, fmi_logger, logged_errors, status_name

#: fmi2GetReal, fmi2SetReal, fmi2GetBoolean: (component, value references, count, values) -> status.
ARRAY_CALL = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p)
#: fmi2DoStep: (component, current communication point, step size, no set FMU state prior) -> status.
STEP_CALL = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)
#: The file this project's build puts in an FMU's ``resources/`` (``mwip_cosim.build.fmus.RUNTIME_FILE``): the
#: runtime reads the slave's module, class and the FMU's GUID from it at fmi2Instantiate.
RUNTIME_FILE = "runtime.txt"

#: The same, called without releasing the GIL: for FMUs on this project's runtime, which runs the
#: slave's Python in the calling thread and takes the GIL at once (two GIL hand-offs less per call).
ARRAY_CALL_GIL_HELD = ctypes.PYFUNCTYPE(
    ctypes.c_int, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_size_t, ctypes.c_void_p
)
STEP_CALL_GIL_HELD = ctypes.PYFUNCTYPE(ctypes.c_int, ctypes.c_void_p, ctypes.c_double, ctypes.c_double, ctypes.c_int)


def runtime_entries(unzipdir: str | Path) -> dict[str, str]:
    """The ``key=value`` lines of an unpacked FMU's ``resources/runtime.txt``; empty if it has none.

    Parameters
    ----------
    unzipdir : str or pathlib.Path
        The unpacked FMU.

    Returns
    -------
    dict of str to str
        ``module``, ``class``, ``guid``, ``libpython`` for an FMU of this project's build.
    """
    try:
        text = (Path(unzipdir) / "resources" / RUNTIME_FILE).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return {}
    return dict(line.split("=", 1) for line in text.splitlines() if "=" in line)


def on_project_runtime(unzipdir: str | Path, guid: str) -> bool:
    """Whether an unpacked FMU's binary is this project's Python runtime.

    Its ``resources/runtime.txt`` names a module, a class and the FMU's own GUID: what the project's
    build writes and its runtime reads.

    Parameters
    ----------
    unzipdir : str or pathlib.Path
        The unpacked FMU.
    guid : str
        The GUID of its model description.

    Returns
    -------
    bool
        True for an FMU on this project's runtime.
    """
    entries = runtime_entries(unzipdir)
    return bool(entries.get("module")) and bool(entries.get("class")) and entries.get("guid") == guid


class Instance:
    """One instantiated FMU with cached value references and bound FMI functions.

    The FMU is unpacked (unless ``unzipdir`` is given), loaded and instantiated with a logger of
    its own; :meth:`free` terminates and frees it and removes what it unpacked.

    Parameters
    ----------
    name : str
        Instance name: the FMU's ``instanceName`` and the name its messages are logged under.
    path : pathlib.Path
        The ``.fmu`` file.
    log : list of LogRecord
        Where the FMU's messages go (shared by the instances of one run).
    logging_on : bool
        ``loggingOn`` of fmi2Instantiate.
    unzipdir : pathlib.Path, optional
        The FMU already unpacked there; it is the caller's and is left in place.

    Attributes
    ----------
    name : str
        Instance name.
    log : list of LogRecord
        The shared log.
    md : fmpy.model_description.ModelDescription
        The FMU's model description.
    unzipdir : str
        Where the FMU is unpacked.
    variables : dict of str to fmpy.model_description.ScalarVariable
        Every model variable by name.
    fmu : fmpy.fmi2.FMU2Slave
        The fmpy slave, for the calls that are not in the stepping loop.
    component : int
        The fmi2Component.
    get_real, set_real, get_boolean, do_step : ctypes function
        fmi2GetReal, fmi2SetReal, fmi2GetBoolean, fmi2DoStep with fmpy's argument types; they
        return the status and raise nothing.
    raw_get_real, raw_set_real, raw_get_boolean : ctypes function
        The same functions as :data:`ARRAY_CALL` (:data:`ARRAY_CALL_GIL_HELD` on this project's
        runtime): plain addresses as arrays, at no conversion cost, so that the FMU reads and writes a
        result row directly.
    raw_do_step : ctypes function
        fmi2DoStep as :data:`STEP_CALL` (:data:`STEP_CALL_GIL_HELD`).
    project_runtime : bool
        The FMU's binary is this project's runtime (:func:`on_project_runtime`).
    real_outputs, bool_outputs : list of fmpy.model_description.ScalarVariable
        The Real and the Boolean outputs, in model-description order.
    out_real_vr, out_bool_vr : ctypes array of c_uint
        Their value references.
    feedthrough : dict of str to set of str
        The inputs each output depends on directly (``<ModelStructure>``).
    owns_unzipdir : bool
        Whether :meth:`free` removes ``unzipdir``.
    freed : bool
        Whether :meth:`free` ran.
    """

    def __init__(
        self, name: str, path: Path, log: list[LogRecord], logging_on: bool, unzipdir: Path | None = None
    ) -> None:
        from fmpy import calloc, extract, free, read_model_description
        from fmpy.fmi2 import (
            FMU2Slave,
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self.name = name
        self.log = log
        if not path.is_file():
            raise CosimError(f"{name}: FMU {path} not found (build it with `python build_fmus.py`)")
        self.md = read_model_description(str(path))
        if self.md.coSimulation is None:
            raise CosimError(f"{name}: {path} is not a co-simulation FMU")
        # An unpacked directory given by the caller is the caller's; our own is removed by free().
        self.owns_unzipdir = unzipdir is None
        self.unzipdir = extract(str(path)) if unzipdir is None else str(unzipdir)
        self.variables = {v.name: v for v in self.md.modelVariables}

        # The callbacks live as long as this object: the runtime calls them until fmi2FreeInstance.
        self._logger = fmi2CallbackLoggerTYPE(fmi_logger(log, name))
        callbacks = fmi2CallbackFunctions()
        callbacks.logger = self._logger
        callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        # No fmpy.logging.addLoggerProxy: it keeps one logger for the whole process (the last one
        # given), so every instance's messages would reach the last instance's log.
        self._callbacks = callbacks
        self.fmu = FMU2Slave(
            guid=self.md.guid,
            unzipDirectory=self.unzipdir,
            modelIdentifier=self.md.coSimulation.modelIdentifier,
            instanceName=name,
        )
        try:
            self.fmu.instantiate(callbacks=callbacks, loggingOn=logging_on)
        except Exception as exc:
            if self.owns_unzipdir:
                shutil.rmtree(self.unzipdir, ignore_errors=True)
            raise CosimError(f"{name}: {path.name} cannot be instantiated ({exc}){logged_errors(log, name)}") from None
        self.freed = False
        self.component = self.fmu.component
        # fmpy's FMU methods raise on an error status; the master needs the status itself, to name
        # the function, the time and the FMU's logged reason. fmpy gives each function of its
        # ``dll`` its argument types when it loads the library, and ctypes caches a function looked
        # up as an attribute: these are the same typed functions, without fmpy's private table.
        dll = self.fmu.dll
        self.get_real = dll.fmi2GetReal
        self.set_real = dll.fmi2SetReal
        self.get_boolean = dll.fmi2GetBoolean
        self.do_step = dll.fmi2DoStep
        self._enter_initialization_mode = dll.fmi2EnterInitializationMode
        self._exit_initialization_mode = dll.fmi2ExitInitializationMode
        # The same functions with plain address arguments, for the stepping loop: an int converts
        # to a pointer at no cost, so the FMU reads and writes the result rows directly.
        # Any other FMU's functions release the GIL, so that its C code runs beside other Python threads.
        #: True if the FMU's binary is this project's runtime (it reads ``resources/runtime.txt``).
        self.project_runtime = on_project_runtime(self.unzipdir, self.md.guid)
        array_call, step_call = (
            (ARRAY_CALL_GIL_HELD, STEP_CALL_GIL_HELD) if self.project_runtime else (ARRAY_CALL, STEP_CALL)
        )
        self.raw_get_real = array_call(_address(dll.fmi2GetReal))
        self.raw_set_real = array_call(_address(dll.fmi2SetReal))
        self.raw_get_boolean = array_call(_address(dll.fmi2GetBoolean))
        self.raw_do_step = step_call(_address(dll.fmi2DoStep))
        outputs = [v for v in self.md.modelVariables if v.causality == "output"]
        self.real_outputs = [v for v in outputs if v.type == "Real"]
        self.bool_outputs = [v for v in outputs if v.type == "Boolean"]
        unsupported = [v.name for v in outputs if v.type not in ("Real", "Boolean")]
        if unsupported:
            raise CosimError(f"{name}: outputs of type other than Real/Boolean are not supported: {unsupported}")
        self.out_real_vr = _value_references(self.real_outputs)
        self.out_bool_vr = _value_references(self.bool_outputs)
        self.feedthrough: dict[str, set[str]] = {}
        for unknown in self.md.outputs:
            deps = unknown.dependencies
            # No dependencies attribute means "may depend on every input" (FMI 2.0 spec, 2.2.8).
            self.feedthrough[unknown.variable.name] = (
                {v.name for v in self.md.modelVariables if v.causality == "input"}
                if deps is None
                else {d.name for d in deps if d.causality == "input"}
            )

    def variable(self, name: str):
        """A model variable by name.

        Parameters
        ----------
        name : str
            Variable name.

        Returns
        -------
        fmpy.model_description.ScalarVariable
            The variable.

        Raises
        ------
        CosimError
            If the FMU has no such variable.
        """
        try:
            return self.variables[name]
        except KeyError:
            raise CosimError(f"{self.name} has no variable {name!r}") from None

    def check(self, status: int, function: str, t: float | None = None) -> None:
        """Raise if an FMI call failed (a status above fmi2Warning).

        Parameters
        ----------
        status : int
            The fmi2Status the call returned.
        function : str
            The FMI function, for the message.
        t : float, optional
            The communication point, for the message.

        Raises
        ------
        CosimError
            ``"<name>: <function> returned <status>[ at t = ... s][: logged errors]"``.
        """
        if status > 1:
            at = "" if t is None else f" at t = {t:.9g} s"
            raise CosimError(
                f"{self.name}: {function} returned {status_name(status)}{at}{logged_errors(self.log, self.name)}"
            )

    def set_start_value(self, name: str, value: float | int | bool | str) -> None:
        """Set a parameter or input before initialization, converted to the variable's type.

        Parameters
        ----------
        name : str
            Variable name.
        value : float, int, bool or str
            The value; for a Boolean, a string such as ``"true"`` or ``"0"`` too.

        Raises
        ------
        CosimError
            If the variable is not a parameter or input, the value does not convert, or the FMU
            refuses it.
        """
        var = self.variable(name)
        if var.causality not in ("parameter", "input"):
            raise CosimError(f"{self.name}.{name} is a {var.causality}, not a parameter or input")
        try:
            if var.type == "Real":
                self.fmu.setReal([var.valueReference], [float(value)])
            elif var.type in ("Integer", "Enumeration"):
                self.fmu.setInteger([var.valueReference], [int(value)])
            elif var.type == "Boolean":
                self.fmu.setBoolean([var.valueReference], [parse_bool(value)])
            else:
                self.fmu.setString([var.valueReference], [str(value)])
        except ValueError as exc:
            raise CosimError(f"{self.name}.{name}: cannot set {value!r}: {exc}") from None
        except Exception as exc:
            raise CosimError(f"{self.name}.{name}: setting {value!r} failed: {exc}") from None

    def enter_initialization_mode(self) -> None:
        """fmi2EnterInitializationMode.

        Raises
        ------
        CosimError
            If it returns an error status.
        """
        self.check(self._enter_initialization_mode(self.component), "fmi2EnterInitializationMode")

    def exit_initialization_mode(self) -> None:
        """fmi2ExitInitializationMode; an error the FMU only logged fails it too.

        The master is generic: an FMU whose runtime cannot return fmi2Error here (pythonfmu's own,
        for one) reports invalid parameters only through its log.

        Raises
        ------
        CosimError
            If it returns an error status or the instance has logged an error.
        """
        self.check(self._exit_initialization_mode(self.component), "fmi2ExitInitializationMode")
        errors = logged_errors(self.log, self.name)
        if errors:
            raise CosimError(f"{self.name}: initialization failed{errors}")

    def free(self) -> None:
        """Terminate (unless it failed with an error) and free the instance and its unpacked FMU, once; never raises."""
        if not self.freed:
            self.freed = True
            try:
                # Not after an fmi2Error (which comes with a logged error): FMI 2.0's state machine
                # (4.2.4) allows no fmi2Terminate there, and an FMU on this project's runtime says so.
                if not any(r.instance == self.name and r.status >= 3 for r in self.log):
                    self.fmu.terminate()
            except Exception:  # a failed instance may refuse to terminate; it is freed all the same
                pass
            try:
                self.fmu.freeInstance()
            except Exception:
                pass
            if self.owns_unzipdir:
                # Safe once freed: the slave's modules are imported and cached at instantiation.
                shutil.rmtree(self.unzipdir, ignore_errors=True)


def _address(function: object) -> int:
    return ctypes.cast(function, ctypes.c_void_p).value


def _value_references(variables: list) -> ctypes.Array:
    return (ctypes.c_uint * len(variables))(*[v.valueReference for v in variables])


def parse_bool(value: object) -> bool:
    """A Boolean from a value given on a command line or in a file: ``1/0, true/false, yes/no, on/off``.

    The one reading of Boolean values of the project (``--set``, SSP parameter values).

    Parameters
    ----------
    value : object
        A string (case-insensitive) or anything ``bool()`` takes.

    Returns
    -------
    bool
        The value.

    Raises
    ------
    ValueError
        For a string that is none of those words.
    """
    if isinstance(value, str):
        if value.lower() in ("1", "true", "yes", "on"):
            return True
        if value.lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(f"not a boolean: {value!r}")
    return bool(value)
