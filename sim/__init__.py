"""Simulation: scenes, robots, dual LiDAR, camera, radio, and the search-and-rescue mission.

Kept light on import: PyBullet, Open3D and the ray casters are imported by the modules that
need them.
"""
