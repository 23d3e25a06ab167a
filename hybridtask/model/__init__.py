"""The models: the environment (its parameterization and Lagrangian), the robot (Pinocchio),
the coupled system and its compiled forms (docs/model.md)."""
