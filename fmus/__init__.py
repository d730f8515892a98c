"""The FMUs wrapping ``plants`` and ``controllers``, in two kinds from the same model code.

The pythonfmu units (FMI 2.0 co-simulation): one slave module per unit (``varload_*.py``), their
base class (``base.py``), the variables' bounds (``bounds.py``), the exact InitialUnknowns
(``dependencies.py``), each FMU's documentation page (``documentation.py``), the build
(``build.py``) and the C status shim (``shim/``). The native units (``native/``): the same
units' hooks traced on sympy symbols and printed as C (``native/trace.py``,
``native/codegen.py``), with Model Exchange and exact directional derivatives
(``native/model_exchange.py``, ``native/jacobian.py``), built as FMI 2.0 (``native/fmi2.py``)
and FMI 3.0 (``native/fmi3.py``) FMUs for several platforms (``native/platforms.py``) on the
hand-written C runtime in ``native/runtime/``. docs/fmus.md describes both."""

FMU_KINDS = ("native", "python")  # the units a system can hold: generated C, or pythonfmu (here: light to import)
