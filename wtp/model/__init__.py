"""The arm and the tool: kinematics, limits, inertial parameters (the data every stage reads)."""
