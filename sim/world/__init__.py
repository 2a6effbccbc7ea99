"""World truth: the target and obstacles in closed form, the sensor, exact clearance."""
