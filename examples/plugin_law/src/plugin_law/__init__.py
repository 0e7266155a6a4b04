"""Two control laws from the literature, registered with robosmc (docs/laws.md).

* ``ast_smc``: the adaptive-gain super-twisting law of Shtessel, Taleb & Plestan (2012);
* ``ct_pid``: computed-torque control with integral action (a PID outer loop).

Importing :mod:`plugin_law.laws` registers them; once the package is installed, robosmc
imports it by itself through the entry-point group ``robosmc.laws``.
"""

from plugin_law.laws import ASTSMCGains, CTPIDGains

__all__ = ["ASTSMCGains", "CTPIDGains"]
