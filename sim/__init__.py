"""The simulated world: arena, wind, plumes, sensors, kinematics, lockstep server, launcher, emulators."""
