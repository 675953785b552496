"""The operator side of the tick: the virtual haptic device, teleoperation, the hand on the handle and the scripted trainee."""
