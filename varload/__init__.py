"""varload: robust exact-linearisation control of variable-load machines as FMI units.

The packages live under this namespace: ``varload.plants`` (the models), ``varload.machines``
(each system declared once), ``varload.controllers`` (feedbacks, references, the pre-filter
design), ``varload.fmus`` (the units and their build), ``varload.cosim`` (the generic
co-simulation engine), ``varload.study`` (the paper's study and the ``varload`` command) and
``varload.ssp`` (the SSP sources). In the repository they are its top-level folders; the wheel
and the editable install map them here. Importing ``varload`` imports none of them (every FMU
carries this file).

``varload.batch`` (``varload.cosim.batch.batch``) is the one name exported here, loaded on first
use.
"""


def __getattr__(name: str):
    if name == "batch":  # lazily: importing varload stays free (every FMU imports this file)
        from varload.cosim.batch import batch

        return batch
    raise AttributeError(f"module 'varload' has no attribute {name!r}")
