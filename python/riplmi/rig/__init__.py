"""The rig: the MuJoCo model of the rotary pendulum (MJCF, parameters, linearisation), its
sensing chain and estimator design, and the scenarios run on it."""
