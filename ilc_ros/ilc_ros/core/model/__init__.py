"""The arm's model: the Pinocchio robot, URDF inertias, and identification from a trial."""
