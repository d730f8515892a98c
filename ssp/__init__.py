"""The closed loops as SSP 1.0 sources (data, not code): one folder per system with its
SystemStructure.ssd and one .ssv per unit, generated from study/systems.py by
``python -m varload.study.systems``. Shipped in the wheel so that an installed varload can pack them."""
