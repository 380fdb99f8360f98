"""A test FMU with the plant's interface whose doStep fails from ``fail_time`` on.

The master is generic; this FMU checks that it stops on a failed step, says
which FMU failed and when, and keeps the rows recorded before.
"""

from mwip_test_plant_outputs import register_plant_outputs
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real
from pythonfmu.enums import Fmi2Status


class FailingPlant(Fmi2Slave):
    """Holds its outputs at zero; doStep returns Discard (False) once t >= fail_time."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.fail_time = 0.5
        self.register_variable(Real("u", causality=Fmi2Causality.input, variability=Fmi2Variability.continuous))
        self.register_variable(Real("fail_time", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed))
        register_plant_outputs(self)

    def to_xml(self, model_options=None):
        """Declare that no output depends on the input at the same instant (no feedthrough)."""
        root = super().to_xml(model_options or {})
        for unknown in root.find("ModelStructure/Outputs"):
            unknown.set("dependencies", "")
        return root

    def do_step(self, current_time, step_size):
        if current_time + 0.5 * step_size >= self.fail_time:
            self.log(f"planted failure at t = {current_time}", Fmi2Status.error)
            return False
        return True
