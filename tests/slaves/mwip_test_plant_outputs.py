"""The plant's outputs for the test slaves: ``theta_w ... omega_b``, held at zero.

Bundled beside each slave script (``tests/conftest.py``, ``build_test_slave``).
"""

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Real

STATES = ("theta_w", "omega_w", "theta_b", "omega_b")


def register_plant_outputs(slave: Fmi2Slave) -> None:
    """Set the four state outputs of ``slave`` to zero and register them (exact initial values)."""
    for name in STATES:
        setattr(slave, name, 0.0)
        slave.register_variable(
            Real(
                name,
                causality=Fmi2Causality.output,
                variability=Fmi2Variability.continuous,
                initial=Fmi2Initial.exact,
            )
        )
