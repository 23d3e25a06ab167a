"""The commands of the command line as library functions: validate, compile, simulate and
the simulation report."""
