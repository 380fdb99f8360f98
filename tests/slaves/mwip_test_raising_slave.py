"""A test FMU (plain pythonfmu, none of our adapters' guards) whose methods raise Python exceptions.

``do_step`` raises from ``raise_time`` on; ``exit_initialization_mode`` raises when
``raise_at_init`` is set to 1. The runtime must turn each exception into fmi2Error with
the traceback in the log, and keep the instance usable (fmi2Reset, fmi2FreeInstance).

With ``interrupt_in_step`` = 1, ``do_step`` sends SIGINT to its own process, computes for
a while and sets ``theta_w`` = 1: where SIGINT is held back during doStep, as the runtime
does, the step completes and the KeyboardInterrupt arrives in the host after the call.

With ``step_delay`` > 0, ``do_step`` sleeps that long [s] (the GIL released): calls of two
instances then overlap in time, for the tests of the SIGINT hold across FMU binaries.
"""

import os
import signal
import time

from mwip_test_plant_outputs import register_plant_outputs
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class RaisingSlave(Fmi2Slave):
    """Outputs ``u`` = 0 and ``theta_w`` ... = 0; ``do_step`` raises ZeroDivisionError from ``raise_time``."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.raise_time = 0.002
        self.raise_at_init = 0.0
        self.interrupt_in_step = 0.0
        self.step_delay = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        for name in ("raise_time", "raise_at_init", "interrupt_in_step", "step_delay"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        register_plant_outputs(self)

    def exit_initialization_mode(self):
        # A message with '%' in it: a printf-formatting host must show it as it is.
        self.log("initialized: 100% of 3 parameters (%d, %s are not formats here)", Fmi2Status.warning)
        if self.raise_at_init:
            raise RuntimeError("planted exception in exit_initialization_mode")

    def do_step(self, current_time, step_size):
        if self.step_delay:
            time.sleep(self.step_delay)
        if self.interrupt_in_step:
            os.kill(os.getpid(), signal.SIGINT)
            sum(i * i for i in range(200_000))  # Python code runs on: a KeyboardInterrupt would land here
            self.theta_w = 1.0
            return True
        if current_time + 0.5 * step_size >= self.raise_time:
            return 1 / 0  # planted: a ZeroDivisionError escapes to the runtime
        return True
