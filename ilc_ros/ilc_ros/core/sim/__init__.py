"""The simulated arm and its loops: plant, the offline and lockstep loop, timing, factories."""
