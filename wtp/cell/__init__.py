"""The simulated cell: MuJoCo physics, the joint servo, the F/T sensor and encoder models."""
