"""The paper's study on top of the generic co-simulation engine ``cosim``: the four closed loops
as SSP systems (``systems``), the main job and its claims (``reproduce``, ``claims``,
``figures``), the robustness map (``robustness``), the FMI Cross-Check export (``crosscheck``),
the containers' exposed variables, and the ``varload`` command line (``cli``)."""
