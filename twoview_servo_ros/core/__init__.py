"""Pure numpy/OpenCV core: models, estimation, trajectories, controllers, synthetic loop.

Nothing under ``core`` imports the ROS client library or the physics engine.
"""
