"""Parameter variants the tests give other tools: every value must reach its FMU there."""

from __future__ import annotations

#: The paper's scenario with one plant and two controller values changed: the start theta_b(0), the layer phi,
#: and Tf, which alone sets when the augmenting cubic v(t) of eq. (32) ends: controller.v is 0 from Tf on, so
#: a tool that dropped the controller's values shows it in v, whatever its exchange.
VARIANT = {"plant.theta_b0": -0.1, "controller.phi": 0.1, "controller.Tf": 0.5}
