"""The simulated robot: the PyBullet world and its objects, the cameras, the arm, the simulated
person (gaze, calibration, answers), the scenarios and scenes, and the sim backend that offers
the ports of ``gazeteach.ports``. Imports ``gazeteach`` only; nothing below the application layer
imports it (ARCHITECTURE.md)."""
