"""The simulated closed loop: p3dx_sim (PyBullet P3-DX) and the three servo nodes.

    ros2 launch twoview_servo_ros sim.launch.py scene:=mixed start:='1.0 -3.0 0.0' rig:=typical

With ``teach:=true`` (the default) the one-shot ``sim_teach`` process teaches by showing, as
``twoview-servo sim`` does: the robot is put at the target pose, the target image captured,
the robot put at the start and the servo started; the robot then homes. The simulator runs
on the wall clock unless ``lockstep:=true``, and the servo nodes on its /clock
(``use_sim_time``). ``--show-args`` lists the arguments.

What runs, with which params files, overrides and remaps, comes from the package's process
graph (``twoview_servo_ros.processes.graph.launch_specs('sim', ...)``), the table
``twoview-servo sim`` starts its own processes from; this file only names the graph
(``twoview_servo_ros.processes.launching`` makes the actions).
"""
from twoview_servo_ros.processes.launching import description

GRAPH = 'sim'


def generate_launch_description():
    return description(GRAPH)
