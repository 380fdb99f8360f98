"""A test FMU for the FMI state machine's table (``tests/test_state_machine.py``): a step's outcome on request.

The input ``outcome`` decides what the next fmi2DoStep returns: 0 fmi2OK; 2 fmi2Discard (the
slave's False, pythonfmu's convention: the instance goes to stepFailed); 4 fmi2Fatal (a message
logged with fmi2Fatal: the fatal state). The project's FMUs reach neither state: a step they
cannot take is an fmi2Error.
"""

from mwip_test_plant_outputs import register_plant_outputs
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class StateSlave(Fmi2Slave):
    """Outputs ``theta_w`` ... held at zero; inputs ``u`` (unused) and ``outcome``."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.outcome = 0.0
        for name in ("u", "outcome"):
            self.register_variable(Real(name, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        register_plant_outputs(self)

    def do_step(self, current_time, step_size):
        if self.outcome == 2:
            self.log(f"planted discard at t = {current_time}", Fmi2Status.discard)
            return False
        if self.outcome == 4:
            self.log(f"planted fatal error at t = {current_time}", Fmi2Status.fatal)
        return True
