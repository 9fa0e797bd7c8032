"""The closed loop: the native rollout engine, a scenario run to its verdict, the swing-up, the
delay-differential simulation, the trajectory and its metrics."""
