"""A run of a task: the desired trajectory (profiles, reference), the integration of the
coupled dynamics, the per-sample kernels and the checks."""
