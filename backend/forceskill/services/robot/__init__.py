"""The robot lab: rho studies, their objectives and SIMULATED robot, DMP and medium experiments."""
