"""Limits the command line shows as option defaults; this module imports nothing, so that
``hybridtask --help`` can read them without loading the library."""

__all__ = ["MAX_STEPS"]

# The work a run may take by default, in integration steps (samples × RK4 substeps): about
# an hour of a 1 kHz task. A longer run is an input error naming the option that raises it,
# not a wait of hours. Every command checks it after its options are applied.
MAX_STEPS = 4_000_000
