"""Operator devices: what holds the handle (a scripted trainee, the browser, a network or a Force Dimension device), and the safety between the fixtures and the device."""
