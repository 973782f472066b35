"""The simulated R1: a MuJoCo plant that applies the driver's motor law, and its configuration."""
