"""Floating-point code generation of the ideal loop's hot kernels.

:data:`FAST` is the ``fastmath`` flag set of the kernels that step the full-digital run (the
scalar RK stage path, the evaluation of accepted states, the integrator, the probe/cone's
wrench): fused multiply-add (``contract``), reassociation (``reassoc``), reciprocals
(``arcp``) and signed zeros (``nsz``). They change results in the last bits only (a fused
multiply-add rounds once instead of twice) and make the steps faster (docs/performance.md).
The flags that assume no NaN or infinity (``nnan``, ``ninf``) are left out: the loop's
finiteness check must see a NaN to stop a run on it.
"""

FAST = {"contract", "reassoc", "arcp", "nsz"}  #: a set (numba takes bool, dict or set); do not modify
