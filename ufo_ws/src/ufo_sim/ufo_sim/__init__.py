"""PyBullet simulation of ufo platforms and the sim-in-the-loop demo."""
