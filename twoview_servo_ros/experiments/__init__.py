"""Experiments on the core and the simulator: the closed loop through the nodes and its
evaluation, rendered sweeps, the bench, replays of recorded runs, plots and probes."""
